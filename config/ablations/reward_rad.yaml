# Ablation (training): the reward's angles in radians, with the normalisation ranges left as they are
# (they fit degrees, so almost every stable controller normalises near 1).
evaluator:
  ros__parameters:
    angle_unit: rad
