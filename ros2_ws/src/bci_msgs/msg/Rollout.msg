# A segment of experience from one actor, for the RL learner (which computes values itself).
std_msgs/Header header
string actor_id
uint32 policy_version         # version of the weights the segment was collected with
uint64 session                # when this actor started (ns since the epoch): a restarted actor begins a later session
uint32 sequence               # this actor's segment count from 0 in its session: the learner counts gaps as lost rollouts
uint32 obs_dim
float32[] observations        # n x obs_dim, row-major
uint8[] actions               # n
float32[] rewards             # n
bool[] dones                  # n: episode ended after this step
bool[] timeouts               # n: ... at the step limit (its return is not one of its actions': kept out of B_RL)
float32[] timeout_observations  # (number of timeouts) x obs_dim, row-major: the state each of those ended in
float32[] log_probs           # n: behaviour log-probability of the action
string[] behaviour            # n: policy that chose each action ("hf" or "rl")
float32[] last_observation    # obs_dim: observation after the last step (for bootstrapping)
