# Ablation (test time): the twin's arm friction at the high end of the hardware's 0.3 .. 1 mN m.
plant:
  ros__parameters:
    twin: {coulomb_friction: 0.001}
