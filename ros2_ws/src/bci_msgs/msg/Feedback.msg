# A label for one query: raw from a source (oracle, EEG decoder), or gated by the arbiter.
std_msgs/Header header
uint64 query_id               # the query it answers
int8 label                    # LABEL_GOOD, LABEL_BAD or LABEL_NONE (timed out / rejected)
float32 probability           # the source's probability that the action was good
string source                 # "oracle", "eeg", "timeout", ...
float32 latency_s             # seconds from the query's onset to the label
uint32 episode                # copied from the query, so (s, a, f) is complete
uint32 step
uint32 state_id
float32[] observation
uint8 action
int8 LABEL_BAD = 0
int8 LABEL_GOOD = 1
int8 LABEL_NONE = -1
