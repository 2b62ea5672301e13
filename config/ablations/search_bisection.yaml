# The margin search splitting each interval at its middle (bisection), as it did until 2026-12-24:
# the default splits it three quarters of the way from the level known stable, because a stable
# level costs runs_per_level runs and an unstable one often a single run. README "Rig time".
# `--config config/ablations/search_bisection.yaml`.
evaluator:
  ros__parameters:
    search_split: 0.5
