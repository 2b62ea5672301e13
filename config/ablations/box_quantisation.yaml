# Ablation (training): the gain box cut so that one encoder count (0.00307 rad) moves the command by at
# most 0.5 V through any gain: |theta_beta|, |theta_alpha| <= 0.5 / 0.00307 = 163 (not binding), and through
# the velocity filter (one count is a step of 0.00307 / 0.002 = 1.53 rad/s, of which (1 - exp(-50 Ts)) = 0.095
# reaches the estimate at once: 0.146 rad/s) |theta_alpha_dot|, |theta_beta_dot| <= 0.5 / 0.146 = 3.4.
optimizer:
  ros__parameters:
    bounds: [[-2.0, 6.0], [-120.0, 0.0], [-2.0, 3.4], [-3.4, 0.0]]
