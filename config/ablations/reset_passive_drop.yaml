# The automatic reset as it was first built: motor off in the drop until the pendulum hangs still
# (its own friction; up to still_timeout), then the swing-up. The default brakes the pendulum's
# energy and the arm in the drop instead (README "Rig time"). `--config config/ablations/reset_passive_drop.yaml`.
qube:
  ros__parameters:
    reset:
      drop_damping_gain: 0.0
      drop_arm_gains: [0.0, 0.0]
