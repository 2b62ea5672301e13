# A controller proposed by the optimiser.
uint32 candidate_id
float64[4] gains                # theta in the controller's convention (u = theta . x)
string method                   # "mobo-gm", "mobo-dm", "mobo-ugm", "scalar-bo", "sobol", "manual", ...
