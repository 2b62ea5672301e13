# The margin search's nominal level (kappa = 1, d = 0) on runs of its own, as it was until 2026-12-23:
# runs_per_level more episodes per search of every nominally stable candidate (the default judges
# that level on the first runs_per_level performance episodes, which run it). README "Rig time".
# `--config config/ablations/nominal_level_own_runs.yaml`.
evaluator:
  ros__parameters:
    nominal_level_from_performance: false
