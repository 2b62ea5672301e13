# The Qube Servo 2 bridge (crate furuta-qube): `furuta node plant -p profile:=qube`, and the reset of
# `-p reset:=swing_up` on the simulated twin. ROS 2 parameter-file form, section `qube`; every key is
# required; unknown keys are rejected. Angles in degrees where the key says _deg.
# Card, card id and library are node options: -p card:=qube_servo2_usb -p card_id:=0 -p hil_library:=PATH.
qube:
  ros__parameters:
    task_buffer_samples: 50        # the reader task's buffer (100 ms at 500 Hz, the watchdog's timeout): a stalled loop gets samples late, not lost; older ones are overwritten and counted as missed
    watchdog_timeout: 0.1          # s without a reload: the card sets 0 V and the amplifier LOW by itself
    late_limit: 0.02               # s: a sample handled later than this past its time (a stalled loop) aborts the episode as a realtime fault, re-run; never data
    arm_encoder_sign: 1            # +1: counts rise as alpha rises (V > 0 drives alpha positive); -1 flips
    pendulum_encoder_sign: 1       # +1: counts rise as beta rises; beta = sign * counts * 2 pi / 2048 + pi (hanging at open)
    arm_limit_deg: 120.0           # |alpha| beyond this while the motor is driven: 0 V, the episode (or reset attempt) fails, named on /diagnostics
    reset:
      still_angle_deg: 3.0         # "hangs still": |beta - pi| below this ...
      still_speed_deg_s: 15.0      # ... and |alpha_dot|, |beta_dot| (windowed) below this ...
      still_time: 0.5              # ... for this long (s), motor off
      still_timeout: 30.0          # s: swing up anyway if the pendulum has not come to rest by then
      drop_damping_gain: 3000.0    # mu_d of the drop's brake, a = -sat(mu_d (E - E_b) sign(beta_dot cos beta)), E_b = -2 gS hanging (rad/s^2 per J); 0 and drop_arm_gains 0: motor off until still
      drop_arm_gains: [15.0, 3.0]  # PD of the drop's brake bringing the arm to rest at its nearest whole turn [1/s^2, 1/s]
      drop_acceleration: 50.0      # cap of the arm acceleration the drop's energy brake asks for (rad/s^2); at the swing-up's 65 the drop wound the arm in realtime trainings (README "The automatic reset with a mass")
      swing_up_gain: 3000.0        # mu in a = sat(mu (E_r - E) sign(beta_dot cos beta)) (rad/s^2 per J), E_r = 0 upright
      swing_up_energy: 2.0         # E_r as a multiple of gS above upright (0 = the workbook's E_r): the arm takes energy back as the pendulum rises
      swing_up_acceleration: 65.0  # sat: the arm acceleration asked for (rad/s^2); the motor model gives the voltage (50 before the reset carried the taped mass: with 9 g the swing-up then left the arm limit; README "The automatic reset with a mass")
      swing_up_voltage: 6.0        # cap of the swing-up voltage (V)
      swing_up_arm_gains: [15.0, 3.0] # PD keeping the arm near 0 during swing-up, on the acceleration [1/s^2, 1/s]
      catch_angle_deg: 20.0        # the balance controller takes over within this of upright
      catch_at_once_arm_deg: 60.0  # a pendulum the episode left upright is caught at once only with |alpha| below this; further out it is let fall and the arm braked home (caught there, a balance past the arm limit failed every attempt: README "Rig time")
      lose_angle_deg: 35.0         # ... and gives up beyond this (motor off, start again)
      catch_q: [2.0, 50.0, 0.0, 0.0]   # the catch after the swing-up, u = theta x: LQR weights Q (diagonal) ... soft on the arm, so a pendulum arriving fast is held before the arm is brought back (it widened the swing-up accelerations that work, 50 to 80 rad/s^2 on the twin: README "The automatic reset with a mass")
      catch_r: 1.0                 # ... and R
      catch_hand_over_deg: 3.0     # the catch hands over to the balance law once |beta| is below this ...
      catch_hand_over_speed_deg_s: 30.0 # ... and |beta_dot| below this
      balance_q: [50.0, 50.0, 0.0, 0.0] # the balance law: LQR weights Q (diagonal) ... (bare pendulum: theta = [6.8271, -46.9111, 2.5836, -3.3159], `furuta lqr --q 50,50,0,0 --r 1 --discrete`); stiffer on the arm than the training LQR, which Coulomb friction leaves off centre
      balance_r: 1.0               # ... and R; both laws are the discrete LQR of the model with the request's scenario mass on the pendulum (its energy for the swing-up too), computed when the mass changes
      balance_arm_integral: 3.0    # V/(rad s) on the integral of alpha (clamped at 1 rad s): recentres the arm against Coulomb friction
      balance_arm_error_limit_deg: 20.0 # cap of the arm's error in the balance law (deg): a pendulum caught with the arm far out is walked back, not thrown past the arm limit
      balance_voltage: 10.0        # cap of the balance voltage (V)
      settle_time: 0.25            # s inside the evaluator's initial-state box before the hand-over; 0.5 s held resets in the box's edge for tens of seconds against the arm's friction, for the same verdicts (README "Rig time"; config/ablations/reset_settle_0.5.yaml)
      velocity_window: 25          # samples: velocities for the box checks are differences over this window (50 ms)
      attempt_timeout: 40.0        # s: a reset attempt that has not reached the box by then failed
      max_failed_attempts: 3       # failed attempts in a row stop the run
      idle_timeout: 30.0           # s the reset may drive the motor with no episode request pending (after an episode, a controller or evaluator gone silent), in any phase: then 0 V, amplifier off, and no reset until the next request
