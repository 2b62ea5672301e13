# Ablation (training and test): the velocity filter's cutoff at 100 rad/s instead of 50.
controller:
  ros__parameters:
    velocity_filter_cutoff: 100.0
