# The controller's answer to /qube/state sample `step` of episode `episode_id`.
builtin_interfaces/Time stamp   # when the command was computed
uint32 episode_id
uint32 step                     # the state step this command answers
float64 voltage                 # commanded motor voltage (V), already clipped to the limit
