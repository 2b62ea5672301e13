# Ablation (training and test): the velocity filter's cutoff at 25 rad/s instead of 50.
controller:
  ros__parameters:
    velocity_filter_cutoff: 25.0
