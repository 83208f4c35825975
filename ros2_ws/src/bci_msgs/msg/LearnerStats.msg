# Progress of a learner or gate, published after every update.
std_msgs/Header header
string learner                # "hf", "rl", "arbiter", ...
uint32 version                # policy version after the update
uint32 labels                 # feedback labels applied
uint32 queries                # queries asked
uint64 steps                  # environment steps seen
float32 loss                  # last loss value (NaN when none)
uint32 purified_size          # size of the purified buffer B_PB
float32 purified_accuracy     # accuracy of B_PB against the ground truth (NaN when empty)
float32 label_accuracy        # accuracy of every label applied (B_HF) against the ground truth (NaN when none)
bool done                     # this update ended the learner's phase (its budget is used up)
string[] names                # further named figures (counters of rejected input, ...)
float64[] values
string[] actor_ids            # rl: the actors it has received rollouts from ...
uint32[] received             # ... the sequence of the last one from each (the actors' flow control) ...
uint64[] sessions             # ... in which of its sessions ...
uint64[] actor_steps          # ... and its steps received, every session (a restarted actor goes on from them) ...
uint64[] actor_episodes       # ... and the episodes those steps ended (a restarted actor's sim numbers on from them)
