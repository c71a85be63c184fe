# Progress of one MO-IRL iteration.
std_msgs/Header header

uint32 iteration

# True when the step was accepted (weights changed and were published).
bool step_accepted

# Step size alpha of the accepted (or last tried) step.
float64 alpha

# Merit values after the iteration: m1 (eq. m1), half the squared cost difference
# 0.5 (w . (Phi* - Phi~))^2 (over (w . Phi*)^2 with moirl.relative_m1, as after a restart);
# m2 (eq. m2), the feature distance ||Phi* - Phi~|| (per-feature normalised unless
# moirl.normalize_merits is false). Summed over the demonstrations.
float64 m1
float64 m2

# Number of sampled trajectories in the partition function (moving window size L in use).
uint32 window_size

# Number of demonstrations learned from.
uint32 demonstrations

bool converged

# Learning stopped (converged, or no acceptable step): it resumes when a demonstration arrives.
bool finished

# Human-readable note (e.g. why learning stopped).
string message

# Wall time of the iteration, s.
float64 wall_time_s

# Relative cost gap w . (Phi* - Phi~) / w . Phi*: how much cheaper the learner's solution is
# than the demonstrations under the learned weights; learning converges below
# moirl.cost_gap_tol (1 %). Last, so that a message of the definition before it (a bag
# recorded earlier) fails to decode instead of being misread.
float64 cost_gap
