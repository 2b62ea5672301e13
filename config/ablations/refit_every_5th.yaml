# Optimiser ablation (README "The optimiser against BoTorch"): the hyperparameters MAP-refitted every
# 5th point from the end of the design on, as shipped before refits at every point below 50 points.
optimizer:
  ros__parameters:
    fit:
      refit_every_point_below: 0
