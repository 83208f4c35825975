# An action the arbiter releases to the simulator.
std_msgs/Header header
uint32 episode                # must equal the episode and step of the sim's current state
uint32 step
uint8 action                  # discrete action index
bool queried                  # true when a human is asked about this action
float32 pace_s                # seconds the motion takes on screen (0: at once)
string policy_id              # copied from the proposal
uint32 policy_version
