# Greedy evaluation of one policy version from every start cell of the task.
std_msgs/Header header
string policy_id              # "hf" or "rl"
uint32 version                # weights version evaluated
uint32 labels                 # feedback labels behind those weights
uint64 steps                  # environment steps behind those weights (RL)
uint32 n_starts               # start cells evaluated
float32 spl                   # mean SPL over the start set
float32 success_rate          # fraction of starts that reached the goal
