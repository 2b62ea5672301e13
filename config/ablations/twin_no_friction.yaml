# Ablation (test time): the hardware twin without its Coulomb friction on the arm.
plant:
  ros__parameters:
    twin: {coulomb_friction: 0.0}
