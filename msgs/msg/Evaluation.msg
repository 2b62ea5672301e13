# The evaluator's answer for one candidate: performance and robustness, raw and normalised to [0, 1].
uint32 candidate_id
float64[4] gains
float64 performance_raw         # mean return over the performance episodes
float64 performance             # normalised performance
float64 robustness_raw          # kappa_min, kappa_max, or delay margin (s); 0 when not nominally stable
float64 robustness              # normalised robustness
string robustness_kind          # "gain", "upper-gain", "delay", "gain+delay" (both, in that order) or "none"
uint32 episodes                 # episodes run for this evaluation
bool stable_nominal             # kappa = 1, d = 0 was stable in every run
bool outlier                    # the long re-check contradicted the margin
float64[] margins_raw           # every margin of robustness_kind in its order (robustness_raw is the first)
float64[] margins               # the same, normalised (robustness is the first)
float64 episode_time            # rig-seconds in this evaluation's episodes (faulted ones included), on the rig's clock
float64 reset_time              # rig-seconds in the automatic resets before them (0 without a reset)
string rig                      # the evaluator that ran it (its node name, with namespace): which rig
