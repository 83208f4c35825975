# A request for human feedback on one executed action.
std_msgs/Header header
uint64 query_id               # unique within a run, from 0
builtin_interfaces/Time onset # when the motion of the action starts on screen (ErrP epochs lock to it)
float32 onset_delay_s         # from the arbiter's decision to that onset
string onset_source           # "screen": seen in the window's pixels; "joint_states": the first moved pose
                              # published (no window); "pose": sent to the window, not seen; "decision": no onset came
uint32 episode
uint32 step
uint32 state_id               # discrete state the action was taken in
float32[] observation         # s_t
uint8 action                  # a_t
float32 confidence            # the confidence that made it a query
