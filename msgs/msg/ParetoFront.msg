# The optimiser's data set after `iteration` evaluations, with the Pareto front marked.
uint32 iteration
float64 hypervolume             # of the front, reference point at the origin of normalised space
string[] objective_names
ParetoPoint[] points
uint32 elbow_candidate_id       # the controller at the elbow of the front
