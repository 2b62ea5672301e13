# furuta-controller: the 500 Hz state-feedback law u = clip(kappa * theta . x_hat, +-voltage_limit).
controller:
  ros__parameters:
    sample_rate_hz: 500.0          # loop rate (Hz); must match the plant's
    velocity_filter_cutoff: 50.0   # rad/s; v_k = a v_{k-1} + (1 - a) dy/Ts with a = exp(-cutoff Ts)
    voltage_limit: 10.0            # V; the Qube Servo 2's recommended limit; range [0, 10]
    max_delay_steps: 200           # largest injectable measurement delay (samples)
