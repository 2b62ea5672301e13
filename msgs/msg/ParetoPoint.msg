# One observation of the optimiser's data set.
uint32 candidate_id
float64[4] gains
float64[] objectives            # normalised objectives, maximised
bool on_front                   # non-dominated among the non-outliers
bool outlier
