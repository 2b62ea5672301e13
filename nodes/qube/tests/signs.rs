//! Zero and sign conventions end to end: the bridge's view of the fake Qube (HIL calls → counts →
//! angles) against the simulated plant driven by the same voltage from the same hanging start.
//! The fake library (furuta-fake-hil) simulates the hardware twin behind `libhil.so`; built by
//! tests/run.sh, else by `crate::fake_library`.

use std::f64::consts::PI;

use furuta_plant::{Plant, PlantConfig};
use furuta_qube::bridge::{Led, Outputs};
use furuta_qube::config::BridgeConfig;
use furuta_qube::convert::Conversion;
use furuta_qube::ffi::Hil;
use furuta_qube::reset::wrap;
use furuta_qube::rig::{HilRig, Rig};

/// Drive `volts` for `samples` samples from hanging at rest; (α, β − π) at the end as the bridge
/// sees them through the card, and as the simulated plant measures them.
fn drive(volts: f64, samples: usize) -> ([f64; 2], [f64; 2]) {
    let cfg = BridgeConfig::default();
    let plant_cfg = PlantConfig::default();
    let hil = Hil::load(Some(&crate::fake_library())).unwrap();
    let mut rig = HilRig::open(&hil, "qube_servo2_usb", "0", &cfg, plant_cfg.sample_rate_hz).unwrap();
    let conv = Conversion::new(&cfg, plant_cfg.encoder_counts_per_rev);
    let mut seen = [0.0; 2];
    for k in 0..samples {
        let inputs = rig.read().unwrap();
        rig.reload().unwrap();
        let (a, b) = conv.measured(inputs.counts);
        seen = [a, wrap(b - PI)];
        let out = Outputs { volts: if k == 0 { 0.0 } else { volts }, enable: true, led: Led::Running };
        rig.write(&out).unwrap();
    }
    rig.shut_down();
    let mut sim = Plant::new(&plant_cfg, "twin", "standard", 0, [0.0, PI, 0.0, 0.0]).unwrap();
    for _ in 0..samples {
        sim.step(volts).unwrap();
    }
    let m = sim.measure();
    (seen, [m.alpha, wrap(m.beta - PI)])
}

#[test]
fn the_bridge_sees_the_simulated_plants_signs_for_the_same_motion() {
    // One card per process: the two runs one after the other (no state or lock file needed).
    for volts in [2.0, -2.0] {
        let (bridge, sim) = drive(volts, 150);
        // V > 0 drives α positive; the pendulum swings back relative to the arm (β − π < 0 for
        // V > 0 in the model's convention); both ways.
        assert_eq!(bridge[0].signum(), volts.signum(), "bridge α {bridge:?} at {volts} V");
        assert_eq!(sim[0].signum(), volts.signum(), "sim α {sim:?} at {volts} V");
        assert_eq!(bridge[1].signum(), sim[1].signum(), "pendulum: bridge {bridge:?}, sim {sim:?} at {volts} V");
        assert!(bridge[1].abs() > 0.02 && sim[1].abs() > 0.02, "the pendulum moved: {bridge:?} {sim:?}");
        // Same model behind both; real-time pacing and the start differ by a sample or two.
        for i in 0..2 {
            let rel = (bridge[i] - sim[i]).abs() / sim[i].abs();
            assert!(rel < 0.25, "axis {i}: bridge {} vs sim {} at {volts} V", bridge[i], sim[i]);
        }
    }
}
