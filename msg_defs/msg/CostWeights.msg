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

# Version of these weights at irl_node: every weight vector it publishes is numbered 1, 2, ...
# (an undo republishes an earlier one under its number); 0 = not versioned (a file, an
# expert). Added last, as IrlStatus.cost_gap: a bag of the definition before it decodes by
# its own stored definition, which lacks these two fields.
uint32 version

# Id of the demonstration whose arrival started the learning that produced these weights
# ('' when none did: learning over the same demonstrations again, or not from IRL).
string demonstration_id
