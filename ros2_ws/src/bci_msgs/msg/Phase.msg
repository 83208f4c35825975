# The stage of Algorithm 1 the graph is in.
std_msgs/Header header
uint8 phase
uint32 labels                 # labels received when the phase began
string reason                 # why it changed
uint8 PHASE_WAITING = 0       # nodes are starting
uint8 PHASE_HF = 1            # learning pi_HF from queried feedback
uint8 PHASE_RL = 2            # PPO with self-imitation
uint8 PHASE_DONE = 3          # the run is over; nodes stop acting
