# Ablation (training): the nominal model without viscous damping (Dr = Dp = 0), so that no controller
# can lean on the courseware's lumped damping. Chosen AFTER the twin ablations showed damping to be what
# breaks transfer: a post-hoc setting, reported as such. The twin (tests) keeps its identified damping.
plant:
  ros__parameters:
    model: {dr: 0.0, dp: 0.0}
