# One finished episode.
std_msgs/Header header
uint32 episode
uint8 outcome                 # State.OUTCOME_* constant
uint32 steps                  # steps taken
uint32 optimal_steps          # shortest path length from the start cell
float32 spl                   # success weighted by path length (Anderson et al. 2018)
float32 episode_return        # undiscounted sum of rewards
string policy_id              # policy that acted ("hf", "rl", "uniform")
uint32 start_state_id
