# One sample of the Qube at step `step` of episode `episode_id`, as the plant measured it.
# Angles are what the encoders report (quantised, offset and noise included), never the true state.
uint8 STATUS_RUNNING=0
uint8 STATUS_DONE=1
uint8 STATUS_FAILED=2
uint8 STATUS_FAULT=3
uint8 STATUS_COMM_FAULT=4

builtin_interfaces/Time stamp   # sim time (lockstep) or hardware clock time of the sample
uint32 episode_id
uint32 step                     # sample index in the episode, 0 = initial state
float64 alpha                   # arm angle as measured (rad), V > 0 drives it positive
float64 beta                    # pendulum angle as measured (rad), 0 = upright
float64 voltage                 # voltage applied over the previous step (V), after saturation
uint8 status                    # STATUS_*: RUNNING until the last sample of the episode
