# Simulated Qube Servo 2 (crate furuta-plant). ROS 2 parameter-file form; every key is required except
# model.jr / model.jp (derived as m L²/12 when absent), the per-scenario fields (0 / false when absent)
# and spread / spreads (none when absent).
# Units SI: s, V, kg, m, rad. Unknown keys are rejected.
plant:
  ros__parameters:
    sample_rate_hz: 500.0          # control and sensor rate; Ts = 2 ms
    substeps: 2                    # RK4 substeps per sample; 1 ms steps, |lambda h| <= 0.03 for the fastest pole; range [2, 64]
    voltage_limit: 10.0            # V: the applied voltage is clipped to +- this (the Qube's motor takes +-10 V); range [0, 10]
    encoder_counts_per_rev: 2048   # both encoders
    # Divergence: beyond these the plant faults (error + fault flag; its measurement freezes).
    max_arm_angle: 60.0                # |alpha| beyond which the plant faults (rad, about 9.5 turns; the simulated card takes whole turns off past 4, so there it bounds one excursion)
    max_arm_speed: 200.0               # |alpha_dot| beyond which the plant faults (rad/s)
    max_pendulum_speed: 200.0          # |beta_dot| beyond which the plant faults (rad/s)
    # Nominal model, Quanser workbook (the equations: docs/protocol.md).
    model:
      rm: 8.4          # armature resistance (ohm)
      kt: 0.042        # torque constant (N m / A)
      km: 0.042        # back-EMF constant (V s / rad)
      mr: 0.095        # arm mass (kg)
      lr: 0.085        # arm length (m)
      mp: 0.024        # pendulum mass (kg)
      lp: 0.129        # pendulum length (m)
      # jr: 5.72e-5    # arm inertia about its centre; default mr lr^2 / 12
      # jp: 3.33e-5    # pendulum inertia about its centre; default mp lp^2 / 12
      dr: 0.0015       # arm damping (N m s / rad)
      dp: 0.0005       # pendulum damping (N m s / rad)
      g: 9.81          # gravitational acceleration (m / s^2)
    # Hardware twin (profile "twin"): for sim-to-real tests, never for training.
    twin:
      dr: 5.0e-6                  # identified arm damping (N m s / rad), in place of the nominal model's
      dp: 1.0e-6                  # identified pendulum damping (N m s / rad), in place of the nominal model's
      extra_arm_inertia: 4.6e-6   # rotor and hub, added to J0 (kg m^2)
      coulomb_friction: 0.0005    # F in tau_f = F tanh(alpha_dot / w) (N m); hardware 0.3e-3 .. 1e-3
      coulomb_width: 0.01         # w (rad/s)
      latency_samples: 1          # voltage applied at step k = command of step k-1
      encoder_offset_counts: [1, 1]   # zero offsets [arm, pendulum] (counts)
    # Perturbation scenarios, on top of the profile.
    scenarios:
      standard: {}
      motor_noise:
        motor_noise_std: 0.5      # N(0, 0.5 V) added to the voltage
      encoder_noise:
        encoder_noise: true       # k in {-4..4} counts, p(0) = 0.6, 0.05 each else
      mass_2g:
        added_mass: 0.002         # kg at the pendulum tip
      mass_5g:
        added_mass: 0.005         # kg at the pendulum tip
      mass_9g:
        added_mass: 0.009         # kg at the pendulum tip
      mass_10g_long:
        added_mass: 0.010         # kg at the tip of the lengthened pendulum
        added_mass_beyond_tip: 0.08   # pendulum 8 cm longer: the mass sits at L = lp + 0.08
    # Parameter spread: with `spread: <name>` the nominal profile draws every episode's plant from
    # spreads.<name>, keyed by the episode's seed (so by training seed, candidate and episode); the twin
    # never takes one. `furuta train --spread public` selects it. Draws: dr, dp, coulomb_friction
    # log-uniform on [lo, hi]; rm, km (kt follows), mr, lr, mp, lp a uniform factor on [lo, hi] of the
    # nominal value (Jr, Jp follow); extra_arm_inertia (kg m^2) and latency_samples (real) uniform;
    # encoder_offset_counts a whole count, uniform, per encoder. Sources in full: docs/experiments.md.
    spread: ""
    spreads:
      public:                      # the public spread of the Qube Servo 2 (docs/experiments.md)
        dr:
          range: [5.0e-6, 1.5e-3]           # arm damping (N m s/rad), drawn log-uniformly
          source: "quanser_robots/SimuRLacra identified 5e-6 ... Quanser courseware 1.5e-3"  # its public source, in short
        dp:
          range: [1.0e-6, 5.0e-4]           # pendulum damping (N m s/rad), drawn log-uniformly
          source: "quanser_robots/SimuRLacra identified 1e-6 ... Quanser courseware 5e-4"  # its public source, in short
        coulomb_friction:
          range: [5.5e-5, 1.1e-3]           # Coulomb friction level on the arm (N m), drawn log-uniformly
          source: "QuanserInterface.jl estimate_friction.jl: breakaway 0.11 V = 0.55 mN m; x0.1 (frictionless models) ... x2"  # its public source, in short
        rm:
          range: [0.8, 1.2]                 # factor on the armature resistance, uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        km:
          range: [0.8, 1.2]                 # factor on the back-EMF constant (the torque constant follows), uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        mr:
          range: [0.8, 1.2]                 # factor on the arm mass, uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        lr:
          range: [0.8, 1.2]                 # factor on the arm length, uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        mp:
          range: [0.8, 1.2]                 # factor on the pendulum mass, uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        lp:
          range: [0.8, 1.2]                 # factor on the pendulum length, uniform
          source: "SimuRLacra default randomiser: std = nominal/5"  # its public source, in short
        extra_arm_inertia:
          range: [0.0, 4.6e-6]              # rotor and hub inertia added to the arm (kg m^2), uniform
          source: "courseware omits it ... Qube-Servo 2 manual rotor 4.0e-6 + hub 0.6e-6"  # its public source, in short
        latency_samples:
          range: [0.0, 1.0]                 # I/O latency in samples (a real number), uniform
          source: "read, compute, write within one 2 ms sample (HIL task): 0 ... 1 sample"  # its public source, in short
        encoder_offset_counts:
          range: [-1, 1]                    # zero offset of each encoder (whole counts), uniform
          source: "pendulum zeroed hanging at card open: within one count (2048/rev)"  # its public source, in short
