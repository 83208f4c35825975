# An event in an EEG stream: a replayed recording's annotation (an action onset and its label).
std_msgs/Header header        # stamp: time of the sample the event is at
uint64 sample                 # index of that sample since the stream started
string description            # the annotation text ("correct", "error", ...)
float32 duration_s            # 0 for an instant
