//! Parameter spread: the nominal profile's uncertain parameters drawn anew for every episode, so that
//! a controller is trained (and its margins estimated) over a family of plants rather than one.
//!
//! Each parameter has a range and the public source of that range (`config/plant.yaml`,
//! `spreads`; the sources in full: docs/experiments.md). How a range is drawn follows from what the
//! parameter is:
//! - dampings `dr`, `dp` and the arm's Coulomb friction: **log-uniform** on [lo, hi] (N·m·s/rad,
//!   N·m), because public sources disagree by orders of magnitude, not by percent;
//! - `rm`, `km` (kt follows km: one constant in SI units), `mr`, `lr`, `mp`, `lp`: **uniform
//!   factor** on [lo, hi] times the nominal value; Jr and Jp follow their mass and length;
//! - `extra_arm_inertia` (kg·m²) and `latency_samples` (a real number of samples: the command of
//!   step k reaches the motor that far into the sample): **uniform** on [lo, hi];
//! - `encoder_offset_counts`: an **integer**, uniform on [lo, hi], for each encoder.
//!
//! The draws depend on the episode's seed alone, which the evaluator derives from (training seed,
//! candidate, episode): the composed simulation stays deterministic, a candidate's plants do not
//! depend on what ran before it, and a re-run faulted episode meets the same plant.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::{PlantError, QubeModel};

/// One parameter's range and where it comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// [lo, hi], lo ≤ hi; units and meaning as the parameter's (see the module doc).
    pub range: [f64; 2],
    /// The public source of the range, in short (in full in docs/experiments.md).
    pub source: String,
}

impl Range {
    fn new(lo: f64, hi: f64, source: &str) -> Self {
        Range { range: [lo, hi], source: source.to_string() }
    }
}

/// How a parameter is drawn from its range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draw {
    LogUniform,
    /// A factor of the nominal value.
    Factor,
    Uniform,
    Integer,
}

/// A named parameter spread (`plant.spreads.<name>`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spread {
    pub dr: Range,
    pub dp: Range,
    pub coulomb_friction: Range,
    pub rm: Range,
    pub km: Range,
    pub mr: Range,
    pub lr: Range,
    pub mp: Range,
    pub lp: Range,
    pub extra_arm_inertia: Range,
    pub latency_samples: Range,
    pub encoder_offset_counts: Range,
}

/// One plant drawn from a spread.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnPlant {
    /// The model with the drawn dampings, masses, lengths and motor constants.
    pub model: QubeModel,
    /// Added to J0 (kg·m²).
    pub extra_arm_inertia: f64,
    /// Coulomb friction level F on the arm (N·m).
    pub coulomb_friction: f64,
    /// I/O latency (samples, real).
    pub latency_samples: f64,
    /// Encoder zero offsets [arm, pendulum] (counts).
    pub encoder_offset_counts: [i32; 2],
}

/// The source of the relative ranges (masses, lengths, motor constants).
const SIMURLACRA: &str = "SimuRLacra default randomiser: std = nominal/5";

/// Mixed into the episode seed so that the spread's stream differs from the noise streams.
const SPREAD_STREAM: u64 = 0xD1B5_4A32_D192_ED03;

impl Spread {
    /// The public spread of the Qube Servo 2's parameters (docs/experiments.md, "The spread").
    pub fn public() -> Self {
        Spread {
            dr: Range::new(5e-6, 1.5e-3, "quanser_robots/SimuRLacra identified 5e-6 ... Quanser courseware 1.5e-3"),
            dp: Range::new(1e-6, 5e-4, "quanser_robots/SimuRLacra identified 1e-6 ... Quanser courseware 5e-4"),
            coulomb_friction: Range::new(
                5.5e-5,
                1.1e-3,
                "QuanserInterface.jl estimate_friction.jl: breakaway 0.11 V = 0.55 mN m; x0.1 (frictionless models) ... x2",
            ),
            rm: Range::new(0.8, 1.2, SIMURLACRA),
            km: Range::new(0.8, 1.2, SIMURLACRA),
            mr: Range::new(0.8, 1.2, SIMURLACRA),
            lr: Range::new(0.8, 1.2, SIMURLACRA),
            mp: Range::new(0.8, 1.2, SIMURLACRA),
            lp: Range::new(0.8, 1.2, SIMURLACRA),
            extra_arm_inertia: Range::new(0.0, 4.6e-6, "courseware omits it ... Qube-Servo 2 manual rotor 4.0e-6 + hub 0.6e-6"),
            latency_samples: Range::new(0.0, 1.0, "read, compute, write within one 2 ms sample (HIL task): 0 ... 1 sample"),
            encoder_offset_counts: Range::new(-1.0, 1.0, "pendulum zeroed hanging at card open: within one count (2048/rev)"),
        }
    }

    /// Every range with its name and how it is drawn, in draw order.
    pub fn ranges(&self) -> [(&'static str, &Range, Draw); 12] {
        use Draw::*;
        [
            ("dr", &self.dr, LogUniform),
            ("dp", &self.dp, LogUniform),
            ("coulomb_friction", &self.coulomb_friction, LogUniform),
            ("rm", &self.rm, Factor),
            ("km", &self.km, Factor),
            ("mr", &self.mr, Factor),
            ("lr", &self.lr, Factor),
            ("mp", &self.mp, Factor),
            ("lp", &self.lp, Factor),
            ("extra_arm_inertia", &self.extra_arm_inertia, Uniform),
            ("latency_samples", &self.latency_samples, Uniform),
            ("encoder_offset_counts", &self.encoder_offset_counts, Integer),
        ]
    }

    /// Checks every range: finite, ordered, positive where drawn log-uniformly or as a factor,
    /// non-negative inertia and latency, integer offsets, and a source.
    pub fn validate(&self, name: &str) -> Result<(), PlantError> {
        for (param, r, draw) in self.ranges() {
            let [lo, hi] = r.range;
            let bad = |reason: &'static str| PlantError::InvalidSpread { spread: name.to_string(), param, range: r.range, reason };
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(bad("needs finite lo <= hi"));
            }
            match draw {
                Draw::LogUniform | Draw::Factor if lo <= 0.0 => return Err(bad("must be > 0")),
                Draw::Uniform if lo < 0.0 => return Err(bad("must be >= 0")),
                Draw::Integer if lo.fract() != 0.0 || hi.fract() != 0.0 => return Err(bad("must be whole counts")),
                _ => {}
            }
            if r.source.trim().is_empty() {
                return Err(bad("has no source: every range says where it comes from"));
            }
        }
        Ok(())
    }

    /// The plant of the episode with this seed, around `nominal`.
    pub fn draw(&self, nominal: &QubeModel, seed: u64) -> DrawnPlant {
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ SPREAD_STREAM);
        let mut value = |r: &Range, draw: Draw| {
            let [lo, hi] = r.range;
            let u: f64 = rng.random();
            match draw {
                Draw::LogUniform => (lo.ln() + u * (hi.ln() - lo.ln())).exp(),
                Draw::Factor | Draw::Uniform => lo + u * (hi - lo),
                // floor of a uniform on [lo, hi + 1): each whole count equally likely.
                Draw::Integer => (lo + u * (hi - lo + 1.0)).floor().min(hi),
            }
        };
        let mut model = nominal.clone();
        model.dr = value(&self.dr, Draw::LogUniform);
        model.dp = value(&self.dp, Draw::LogUniform);
        let coulomb_friction = value(&self.coulomb_friction, Draw::LogUniform);
        model.rm *= value(&self.rm, Draw::Factor);
        let km = value(&self.km, Draw::Factor);
        model.km *= km;
        model.kt *= km;
        let (mr, lr, mp, lp) =
            (value(&self.mr, Draw::Factor), value(&self.lr, Draw::Factor), value(&self.mp, Draw::Factor), value(&self.lp, Draw::Factor));
        // A given inertia scales as m L²; a derived one (None) follows the drawn mass and length.
        model.jr = nominal.jr.map(|j| j * mr * lr * lr);
        model.jp = nominal.jp.map(|j| j * mp * lp * lp);
        model.mr *= mr;
        model.lr *= lr;
        model.mp *= mp;
        model.lp *= lp;
        let extra_arm_inertia = value(&self.extra_arm_inertia, Draw::Uniform);
        let latency_samples = value(&self.latency_samples, Draw::Uniform);
        let encoder_offset_counts =
            [value(&self.encoder_offset_counts, Draw::Integer) as i32, value(&self.encoder_offset_counts, Draw::Integer) as i32];
        DrawnPlant { model, extra_arm_inertia, coulomb_friction, latency_samples, encoder_offset_counts }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draws(n: u64) -> Vec<DrawnPlant> {
        let spread = Spread::public();
        (0..n).map(|seed| spread.draw(&QubeModel::default(), seed)).collect()
    }

    #[test]
    fn public_spread_is_valid() {
        Spread::public().validate("public").unwrap();
    }

    #[test]
    fn draws_stay_within_their_ranges() {
        let s = Spread::public();
        let nominal = QubeModel::default();
        let within = |x: f64, r: &Range, scale: f64| x >= r.range[0] * scale && x <= r.range[1] * scale;
        for d in draws(5000) {
            let m = &d.model;
            assert!(within(m.dr, &s.dr, 1.0) && within(m.dp, &s.dp, 1.0), "{d:?}");
            assert!(within(d.coulomb_friction, &s.coulomb_friction, 1.0), "{d:?}");
            assert!(within(m.rm, &s.rm, nominal.rm) && within(m.km, &s.km, nominal.km), "{d:?}");
            assert_eq!(m.kt / nominal.kt, m.km / nominal.km, "kt follows km");
            assert!(within(m.mr, &s.mr, nominal.mr) && within(m.lr, &s.lr, nominal.lr), "{d:?}");
            assert!(within(m.mp, &s.mp, nominal.mp) && within(m.lp, &s.lp, nominal.lp), "{d:?}");
            assert!(within(d.extra_arm_inertia, &s.extra_arm_inertia, 1.0), "{d:?}");
            assert!(within(d.latency_samples, &s.latency_samples, 1.0), "{d:?}");
            assert!(d.encoder_offset_counts.iter().all(|&c| (-1..=1).contains(&c)), "{d:?}");
            assert_eq!((m.g, m.jr, m.jp), (nominal.g, None, None));
        }
    }

    #[test]
    fn draws_have_the_moments_of_their_distributions() {
        // Monte Carlo against the analytic moments: ln x of a log-uniform draw is uniform on
        // [ln lo, ln hi] (mean the midpoint, variance (ln hi − ln lo)²/12); a factor is uniform;
        // each whole count of the offsets is equally likely. Bounds: 5 standard errors.
        let n = 20_000usize;
        let d = draws(n as u64);
        let s = Spread::public();
        let check = |name: &str, xs: Vec<f64>, lo: f64, hi: f64| {
            let mean = xs.iter().sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            let (m, v) = ((lo + hi) / 2.0, (hi - lo).powi(2) / 12.0);
            let se = (v / n as f64).sqrt();
            assert!((mean - m).abs() < 5.0 * se, "{name}: mean {mean}, expected {m}");
            assert!((var - v).abs() < 0.05 * v, "{name}: variance {var}, expected {v}");
        };
        let ln = |r: &Range| (r.range[0].ln(), r.range[1].ln());
        let (lo, hi) = ln(&s.dr);
        check("ln dr", d.iter().map(|p| p.model.dr.ln()).collect(), lo, hi);
        let (lo, hi) = ln(&s.dp);
        check("ln dp", d.iter().map(|p| p.model.dp.ln()).collect(), lo, hi);
        let (lo, hi) = ln(&s.coulomb_friction);
        check("ln friction", d.iter().map(|p| p.coulomb_friction.ln()).collect(), lo, hi);
        check("lp factor", d.iter().map(|p| p.model.lp / 0.129).collect(), 0.8, 1.2);
        check("latency", d.iter().map(|p| p.latency_samples).collect(), 0.0, 1.0);
        for count in -1..=1 {
            let share = d.iter().filter(|p| p.encoder_offset_counts[1] == count).count() as f64 / n as f64;
            let se = (1.0 / 3.0 * 2.0 / 3.0 / n as f64).sqrt();
            assert!((share - 1.0 / 3.0).abs() < 5.0 * se, "offset {count}: share {share}");
        }
    }

    #[test]
    fn a_seed_gives_the_same_plant_and_seeds_differ() {
        let s = Spread::public();
        let nominal = QubeModel::default();
        assert_eq!(s.draw(&nominal, 42), s.draw(&nominal, 42));
        assert_ne!(s.draw(&nominal, 42), s.draw(&nominal, 43));
    }

    #[test]
    fn given_inertias_scale_with_mass_and_length_squared() {
        let nominal = QubeModel { jr: Some(6e-5), jp: Some(3e-5), ..QubeModel::default() };
        let d = Spread::public().draw(&nominal, 3);
        let (fm, fl) = (d.model.mp / nominal.mp, d.model.lp / nominal.lp);
        assert!((d.model.jp.unwrap() - 3e-5 * fm * fl * fl).abs() < 1e-18);
    }

    #[test]
    fn bad_ranges_are_named() {
        let mut s = Spread::public();
        s.dr.range = [0.0, 1e-3];
        let err = s.validate("mine").unwrap_err().to_string();
        assert!(err.contains("mine") && err.contains("dr") && err.contains("> 0"), "{err}");
        let mut s = Spread::public();
        s.lp.source = " ".into();
        let err = s.validate("mine").unwrap_err().to_string();
        assert!(err.contains("lp") && err.contains("source"), "{err}");
        let mut s = Spread::public();
        s.encoder_offset_counts.range = [-1.5, 1.0];
        assert!(s.validate("mine").unwrap_err().to_string().contains("whole counts"));
    }
}
