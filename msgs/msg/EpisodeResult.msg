# The evaluator's judgement of one episode.
uint32 episode_id
uint32 candidate_id
float64 mean_reward             # return: average reward over the steps run
uint32 steps                    # steps run (fewer than duration / Ts after a failure)
bool stable                     # the stability window held on the measured angles
bool failed                     # |beta| exceeded the failure angle
float64 fail_time               # time of the failure (s); 0 when not failed
bool fault                      # the plant reported a fault (non-finite or diverging state, lost commands)
float64 realised_delay          # mean state -> command latency observed (s)
float64 jitter                  # standard deviation of the sample period observed (s)
