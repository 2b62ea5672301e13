# One experiment: run the controller with gains `gains` (scaled by `kappa`, measurements delayed by
# `delay_steps` samples) on the plant for `duration` seconds from `initial_state`.
uint32 episode_id
uint32 candidate_id
float64[4] gains                # theta, u = kappa * theta . [alpha, beta, alpha_dot, beta_dot]
float64 kappa                   # gain factor
uint32 delay_steps              # injected measurement delay (samples)
float64 duration                # episode length (s)
float64 failure_angle           # the episode stops once |beta| exceeds this (rad); 0 = never
uint64 seed                     # seeds the plant's noise for this episode
string scenario                 # perturbation scenario name, e.g. "standard"
float64[4] initial_state        # true [alpha, beta, alpha_dot, beta_dot] at step 0 (rad, rad/s)
