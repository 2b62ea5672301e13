# Ablation (test time): the hardware twin with the nominal model's damping instead of the identified one.
plant:
  ros__parameters:
    twin: {dr: 0.0015, dp: 0.0005}
