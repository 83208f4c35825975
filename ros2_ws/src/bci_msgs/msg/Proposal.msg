# The actor's choice for one state, before the arbiter gates it.
std_msgs/Header header
uint32 episode                # episode and step of the state this proposal answers
uint32 step
uint8 action                  # proposed discrete action index
float32 confidence            # EDL confidence c of the proposed action (paper eq. 3), in [0, 1)
float32[] probs               # behaviour probabilities over all actions (sum to 1)
string policy_id              # "hf", "rl" or "uniform"
uint32 policy_version         # version of the weights that produced it
