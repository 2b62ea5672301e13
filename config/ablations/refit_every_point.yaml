# Protocol ablation (docs/experiments.md): the GP's hyperparameters MAP-refitted at every point, as the
# code did before `fit.refit_every` (3x slower; the Table I it gave is in the page).
optimizer:
  ros__parameters:
    fit:
      refit_every: 1
