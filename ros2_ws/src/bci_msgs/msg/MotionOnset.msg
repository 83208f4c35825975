# The sim started showing a queried action's motion (stamp: when it was on screen).
std_msgs/Header header
uint32 episode
uint32 step
float32 delay_s               # from the Action message's stamp to the onset
string source                 # "screen", "pose" or "joint_states", as in Query.onset_source
