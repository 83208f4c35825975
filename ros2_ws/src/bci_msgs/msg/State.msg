# What the simulator shows after reset or after executing one action.
std_msgs/Header header        # stamp: when the state was reached; frame_id: task frame ("world")
uint32 episode                # episode counter of this sim, from 0
uint32 step                   # steps taken in this episode (0 right after reset)
uint32 state_id               # index of the discrete cell of the task grid (ground truth key)
float32[] observation         # the policy input s_t (reaching: 3 position + 6 laser ranges, m; navigation: 10
                              # laser ranges, m, distance (m) and angle (rad) to the goal, yaw (rad))
float32[3] position           # end-effector / robot position in the task frame, m
float32 reward                # reward of the transition into this state (0 after reset)
bool done                     # true when the episode ended in this state
uint8 outcome                 # one of the OUTCOME_* constants
uint32 optimal_steps          # shortest path length from this episode's start cell
uint8 OUTCOME_RUNNING = 0
uint8 OUTCOME_GOAL = 1
uint8 OUTCOME_COLLISION = 2
uint8 OUTCOME_TIMEOUT = 3
