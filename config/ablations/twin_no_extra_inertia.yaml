# Ablation (test time): the hardware twin without the rotor and hub inertia on the arm.
plant:
  ros__parameters:
    twin: {extra_arm_inertia: 0.0}
