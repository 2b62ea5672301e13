# furuta-evaluator: turns a candidate into episodes (performance, robustness search, re-check) and judges them.
# Angles in degrees where the key says _deg; the episode requests themselves carry radians.
evaluator:
  ros__parameters:
    sample_rate_hz: 500.0            # Hz; Ts = 1 / rate, must match plant and controller
    episode_duration: 5.0            # s, performance and search episodes
    performance_episodes: 10         # episodes at kappa = 1, d = 0; performance = their mean return
    runs_per_level: 5                # a search level is stable only if all of these runs are
    nominal_level_from_performance: true  # the first runs_per_level performance episodes count as runs of the search's nominal level (kappa = 1, d = 0), which they run (false: the level runs all its own)
    search_split: 0.75               # the margin search tests the next level this fraction of the way from the farthest stable level to the nearest unstable one, in (0, 1); 0.5 = bisection
    failure_angle_deg: 20.0          # |beta| above this fails the episode and stops it; range [0, 180]
    stability_alpha_deg: 8.0         # stability box on the measured arm angle; range [0, 180]
    stability_beta_deg: 4.0          # ... and on the measured pendulum angle; range [0, 180]
    stability_window: 1.0            # s: the box must hold over the LAST this many seconds of an episode
    reward_q: [1.0, 10.0, 0.0, 0.0]  # diag(Q) on [alpha, beta, alpha_dot, beta_dot] (velocities: finite differences)
    reward_r: 8.0                    # weight of the commanded voltage squared
    angle_unit: deg                  # deg | rad: unit of the angles inside the reward (train in deg)
    performance_floor: -500.0        # returns are clipped to [floor, 0]; floor maps to 0
    performance_knee: -20.0          # knee maps to 0.5; 0 maps to 1; linear in between
    robustness_kind: gain            # gain | upper-gain | delay | none (the node's default)
    lower_gain_grid: {start: 0.01, stop: 1.0, step: 0.01}   # kappa levels; must end at 1
    upper_gain_grid: {start: 1.0, stop: 5.0, step: 0.05}    # kappa levels; must start at 1
    delay_grid: {start: 0.0, stop: 60.0, step: 1.0}         # delay levels (samples); must start at 0
    initial_state_range_deg: [2.0, 2.0, 5.0, 5.0]           # uniform in +- this (deg, deg, deg/s, deg/s)
    recheck:
      enabled: true                  # re-check robust candidates over longer episodes
      threshold: 0.5                 # re-check when the normalised robustness is at least this; range [0, 1]
      duration: 10.0                 # s per re-check episode (the stability window stays the last second)
      runs: 5                        # any unstable re-check run marks the candidate an outlier
    max_fault_retries: 3             # a faulted episode is re-run with the same spec at most this often
    seed: 0                          # with the candidate id, fixes every initial state and plant seed
