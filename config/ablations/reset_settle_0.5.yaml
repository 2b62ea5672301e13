# The automatic reset's hand-over as it was before 2026-12-23: 0.5 s inside the evaluator's
# initial-state box (the default is 0.25 s). On the twin the arm's stick-slip near the box's edge then
# held resets in the balance phase for up to tens of seconds: 306 rig-seconds per evaluation against
# 141 (README "Rig time"). `--config config/ablations/reset_settle_0.5.yaml`.
qube:
  ros__parameters:
    reset:
      settle_time: 0.5
