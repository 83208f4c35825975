# Network parameters as flat float32 arrays with names and shapes (never a pickle).
std_msgs/Header header
string policy_id              # "hf" or "rl"
uint32 version                # increases with every update
string[] names                # parameter names, in order
uint32[] ndims                # number of dimensions of each parameter
uint32[] shapes               # all shapes concatenated (sum of ndims entries)
float32[] data                # all parameters concatenated, row-major
