# Weights of the feature-based optimal control cost.
std_msgs/Header header

# IRL iteration that produced these weights (0 for weights not from IRL).
uint32 iteration

# Feature names: "running/<feature>" for stage terms, "terminal/<feature>" for terminal terms.
string[] feature_names

# Non-negative weights, same length and order as feature_names.
float64[] values

# Duration T dt (s) of the problem the weights were learned on, e.g. the demonstration's;
# an MPC keeps their meaning by planning over the same time (0 = unknown).
float64 duration_s

# Where the weights come from.
string SOURCE_IRL=irl
string SOURCE_FILE=file
string SOURCE_EXPERT=expert
string source
