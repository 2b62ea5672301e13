//! furuta-analysis: linear analysis of the Qube about upright: Jacobian, ZOH discretisation, LQR
//! (continuous and discrete), and the analytic gain and delay margins of the sampled closed loop.
//!
//! Controller convention: u = θ · x with x = [α, β, α̇, β̇]; LQR returns K for u = −K x, so θ = −K.

mod error;
mod linear;
mod margins;
mod riccati;

pub use error::AnalysisError;
pub use linear::{Linearization, expm, linearize, zoh};
pub use margins::{LOWER_SCAN_STEP, SampledLoop, UPPER_SCAN_RATIO, spectral_radius_of};
pub use riccati::{care, care_residual, dare, dare_residual, lqr_continuous, lqr_discrete};

use furuta_plant::QubeModel;
use nalgebra::DMatrix;

/// The velocity-filter pole of DESIGN §3: a = exp(−50 Ts).
pub fn default_filter_a(ts: f64) -> f64 {
    (-50.0 * ts).exp()
}

/// LQR gains θ = −K of Q = diag(q), R = r for the nominal model linearised about upright.
/// `discrete`: the ZOH model at `ts` with the per-sample cost Σ xᵀQx + R u² (the episode reward's form);
/// otherwise the continuous ∫ xᵀQx + R u² (`ts` unused).
pub fn lqr_gains(model: &QubeModel, q: [f64; 4], r: f64, discrete: bool, ts: f64) -> Result<[f64; 4], AnalysisError> {
    lqr_gains_of(&model.coefficients(), q, r, discrete.then_some(ts))
}

/// LQR gains θ = −K as [`lqr_gains`], for the model's coefficients (a model with a mass added,
/// say); `ts`: the discrete design at that sample time, `None` the continuous one.
pub fn lqr_gains_of(c: &furuta_plant::Coefficients, q: [f64; 4], r: f64, ts: Option<f64>) -> Result<[f64; 4], AnalysisError> {
    if !(r.is_finite() && r > 0.0) {
        return Err(AnalysisError::InvalidArgument { name: "r", value: r.to_string(), reason: "must be > 0" });
    }
    if q.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(AnalysisError::InvalidArgument { name: "q", value: format!("{q:?}"), reason: "must be finite and >= 0" });
    }
    let lin = linearize(c);
    let qm = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&q));
    let rm = DMatrix::from_element(1, 1, r);
    let k = match ts {
        Some(ts) => {
            if !(ts.is_finite() && ts > 0.0) {
                return Err(AnalysisError::InvalidArgument { name: "ts", value: ts.to_string(), reason: "must be > 0" });
            }
            let (ad, bd) = zoh(&lin.a, &lin.b, ts);
            lqr_discrete(&ad, &bd, &qm, &rm)?
        }
        None => lqr_continuous(&lin.a, &lin.b, &qm, &rm)?,
    };
    Ok([-k[0], -k[1], -k[2], -k[3]])
}

/// ρ of the sampled Qube loop u_k = κ θ [α_{k−d}, β_{k−d}, v_α, v_β] (see [`SampledLoop`]).
pub fn spectral_radius(model: &QubeModel, theta: [f64; 4], kappa: f64, d: usize, ts: f64, filter_a: f64) -> Result<f64, AnalysisError> {
    SampledLoop::qube(&model.coefficients(), ts, filter_a)?.spectral_radius(&theta, kappa, d)
}

/// Smallest κ* ≤ 1 with the loop stable on all of [κ*, 1] at delay d; None if κ = 1 is unstable.
pub fn lower_gain_margin(model: &QubeModel, theta: [f64; 4], d: usize, ts: f64, filter_a: f64) -> Result<Option<f64>, AnalysisError> {
    SampledLoop::qube(&model.coefficients(), ts, filter_a)?.lower_gain_margin(&theta, d)
}

/// Largest κ* ≤ kappa_max with the loop stable on all of [1, κ*] at delay d; None if κ = 1 is unstable.
pub fn upper_gain_margin(
    model: &QubeModel,
    theta: [f64; 4],
    d: usize,
    ts: f64,
    filter_a: f64,
    kappa_max: f64,
) -> Result<Option<f64>, AnalysisError> {
    SampledLoop::qube(&model.coefficients(), ts, filter_a)?.upper_gain_margin(&theta, d, kappa_max)
}

/// Largest delay d ≤ d_max (samples) with the loop stable for all of 0 … d at factor κ; None if d = 0 is
/// unstable.
pub fn delay_margin(
    model: &QubeModel,
    theta: [f64; 4],
    kappa: f64,
    ts: f64,
    filter_a: f64,
    d_max: usize,
) -> Result<Option<usize>, AnalysisError> {
    SampledLoop::qube(&model.coefficients(), ts, filter_a)?.delay_margin(&theta, kappa, d_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 0.002;
    const Q: [f64; 4] = [1.0, 10.0, 0.0, 0.0];
    const R: f64 = 8.0;

    fn qube() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let lin = linearize(&QubeModel::default().coefficients());
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&Q));
        (lin.a, lin.b, q, DMatrix::from_element(1, 1, R))
    }

    #[test]
    fn qube_care_and_dare_have_zero_residual_and_stable_loops() {
        let (a, b, q, r) = qube();
        let x = care(&a, &b, &q, &r).unwrap();
        assert!(care_residual(&a, &b, &q, &r, &x) < 1e-9 * x.abs().max(), "CARE residual");
        let k = lqr_continuous(&a, &b, &q, &r).unwrap();
        assert!((&a - &b * &k).complex_eigenvalues().iter().all(|e| e.re < 0.0));

        let (ad, bd) = zoh(&a, &b, TS);
        let xd = dare(&ad, &bd, &q, &r).unwrap();
        assert!(dare_residual(&ad, &bd, &q, &r, &xd) < 1e-9 * xd.abs().max(), "DARE residual");
        let kd = lqr_discrete(&ad, &bd, &q, &r).unwrap();
        assert!((&ad - &bd * &kd).complex_eigenvalues().iter().all(|e| e.norm() < 1.0));
    }

    #[test]
    fn discrete_lqr_tends_to_the_continuous_one_as_ts_shrinks() {
        // Σ_k (xᵀQx + Ru²) ≈ (1/Ts) ∫ (xᵀQx + Ru²): the same minimiser up to O(Ts).
        let m = QubeModel::default();
        let kc = lqr_gains(&m, Q, R, false, TS).unwrap();
        let kd = lqr_gains(&m, Q, R, true, 1e-5).unwrap();
        for i in 0..4 {
            assert!((kc[i] - kd[i]).abs() < 1e-3 * kc[i].abs().max(1.0), "{kc:?} vs {kd:?}");
        }
    }

    #[test]
    fn lqr_sign_convention() {
        // V > 0 accelerates the arm and, the pendulum lagging, tips it to β > 0 (B = [0, 0, +, +]);
        // catching β > 0 means moving the arm under it, V < 0: a large negative β gain. The arm gain is
        // positive: to bring α > 0 back the loop first pushes further out, tipping β > 0, and the β loop
        // then drives the arm back (the non-minimum-phase arm).
        let th = lqr_gains(&QubeModel::default(), Q, R, false, TS).unwrap();
        assert!(th[1] < 0.0 && th[1].abs() > 10.0 * th[0].abs() && th[0] > 0.0, "{th:?}");
        // Kalman's return-difference identity at s → 0: α is a pure integrator (the zero pole's right
        // eigenvector is e_α), so the 1/s² terms on both sides give |K_α| = √(q_α / R) exactly.
        assert!((th[0].abs() - (1.0f64 / 8.0).sqrt()).abs() < 1e-6, "{th:?}");
    }

    #[test]
    fn lqr_is_stable_at_kappa_one_without_delay() {
        let m = QubeModel::default();
        let th = lqr_gains(&m, Q, R, true, TS).unwrap();
        let rho = spectral_radius(&m, th, 1.0, 0, TS, default_filter_a(TS)).unwrap();
        assert!(rho < 1.0, "ρ = {rho}");
    }

    /// The loop of `SampledLoop`, written out as the controller runs it, on the linear ZOH plant.
    /// Returns the growth rate (‖x_N‖ / ‖x_M‖)^(1/(N−M)).
    fn simulated_growth(ad: &DMatrix<f64>, bd: &DMatrix<f64>, theta: &[f64], kappa: f64, d: usize, a: f64) -> f64 {
        let n = ad.nrows();
        let m = theta.len() / 2;
        let mut x = DMatrix::from_fn(n, 1, |i, _| 0.01 * (i as f64 + 1.0).sin());
        let mut history: std::collections::VecDeque<Vec<f64>> = std::collections::VecDeque::new();
        let mut z_prev = vec![0.0; m];
        let mut v = vec![0.0; m];
        let (big_m, big_n) = (1000, 10_000);
        let mut log_m = 0.0;
        let mut log_shift = 0.0; // renormalise to stay in range
        for k in 0..big_n {
            if k == big_m {
                log_m = log_shift + x.norm().ln();
            }
            let y: Vec<f64> = (0..m).map(|i| x[i]).collect();
            history.push_front(y);
            let z = if history.len() > d { history[d].clone() } else { vec![0.0; m] };
            history.truncate(d + 1);
            let mut u = 0.0;
            for i in 0..m {
                v[i] = a * v[i] + (1.0 - a) * (z[i] - z_prev[i]) / TS;
                u += kappa * (theta[i] * z[i] + theta[m + i] * v[i]);
            }
            z_prev = z;
            x = ad * &x + bd * u;
            // Rescale the whole loop state (linear) to avoid overflow/underflow.
            let s = x.norm();
            if !(1e-100..=1e100).contains(&s) {
                x /= s;
                for h in history.iter_mut() {
                    h.iter_mut().for_each(|e| *e /= s);
                }
                z_prev.iter_mut().for_each(|e| *e /= s);
                v.iter_mut().for_each(|e| *e /= s);
                log_shift += s.ln();
            }
        }
        let log_n = log_shift + x.norm().ln();
        ((log_n - log_m) / (big_n - big_m) as f64).exp()
    }

    #[test]
    fn spectral_radius_matches_the_simulated_growth_rate() {
        let m = QubeModel::default();
        let a = default_filter_a(TS);
        let lp = SampledLoop::qube(&m.coefficients(), TS, a).unwrap();
        let lin = linearize(&m.coefficients());
        let (ad, bd) = zoh(&lin.a, &lin.b, TS);
        let th = lqr_gains(&m, Q, R, true, TS).unwrap();
        for (kappa, d) in [(1.0, 0), (1.0, 5), (0.3, 2), (0.05, 0), (3.0, 12)] {
            let rho = lp.spectral_radius(&th, kappa, d).unwrap();
            let growth = simulated_growth(&ad, &bd, &th, kappa, d, a);
            assert!((rho - growth).abs() < 2e-3, "κ = {kappa}, d = {d}: ρ = {rho}, simulated {growth}");
        }
    }

    #[test]
    fn gain_margins_of_a_scalar_loop_match_the_closed_form() {
        // ẋ = λx + u, u_k = κ θ x_k (no velocity gain): x_{k+1} = (φ + γκθ) x_k, φ = e^{λT},
        // γ = (φ − 1)/λ; stable iff −1 < φ + γκθ < 1, i.e. κ ∈ ((1 − φ)/(γθ) … (−1 − φ)/(γθ)) for θ < 0.
        let (lambda, theta, t): (f64, f64, f64) = (10.0, -40.0, 0.01);
        let phi = (lambda * t).exp();
        let gamma = (phi - 1.0) / lambda;
        let lp = SampledLoop::new(DMatrix::from_element(1, 1, phi), DMatrix::from_element(1, 1, gamma), 1, t, 0.5).unwrap();
        let lower = lp.lower_gain_margin(&[theta, 0.0], 0).unwrap().unwrap();
        let upper = lp.upper_gain_margin(&[theta, 0.0], 0, 100.0).unwrap().unwrap();
        let (lower_exact, upper_exact) = ((1.0 - phi) / (gamma * theta), (-1.0 - phi) / (gamma * theta));
        assert!((lower - lower_exact).abs() < 1e-6, "{lower} vs {lower_exact}");
        assert!((upper - upper_exact).abs() < 1e-6, "{upper} vs {upper_exact}");
        assert_eq!(lp.upper_gain_margin(&[theta, 0.0], 0, 2.0).unwrap(), Some(2.0), "capped");
        assert_eq!(lp.lower_gain_margin(&[-1.0, 0.0], 0).unwrap(), None, "κ = 1 unstable");
    }

    #[test]
    fn delay_margin_of_a_sampled_integrator_matches_the_closed_form() {
        // x_{k+1} = x_k − K x_{k−d} (integrator, ZOH): z^{d+1} − z^d + K = 0 is stable iff
        // 0 < K < 2 sin(π / (2(2d + 1))).
        let t = 0.01;
        let lp = SampledLoop::new(DMatrix::from_element(1, 1, 1.0), DMatrix::from_element(1, 1, t), 1, t, 0.3).unwrap();
        let bound = |d: usize| 2.0 * (std::f64::consts::PI / (2.0 * (2 * d + 1) as f64)).sin();
        for big_k in [1.5, 0.9, 0.3, 0.1, 0.05] {
            let theta = [-big_k / t, 0.0];
            let expected = (0..200).take_while(|&d| big_k < bound(d)).last();
            let got = lp.delay_margin(&theta, 1.0, 199).unwrap();
            assert_eq!(got, expected, "K = {big_k}");
        }
        // And the gain margin at a delay: κ* = bound(d) / K.
        let theta = [-0.2 / t, 0.0];
        let upper = lp.upper_gain_margin(&theta, 3, 100.0).unwrap().unwrap();
        assert!((upper - bound(3) / 0.2).abs() < 1e-6, "{upper} vs {}", bound(3) / 0.2);
    }

    /// Runs the nonlinear plant (quantised encoders) under u_k = κ θ [z_k, v_k] with z delayed by d;
    /// returns the largest |β| (rad) over the last second of `seconds`, or None if |β| passed 20°.
    fn nonlinear_run(profile: &str, theta: [f64; 4], kappa: f64, d: usize, seconds: f64) -> Option<f64> {
        let cfg = furuta_plant::PlantConfig::default();
        let x0 = [0.0, 2f64.to_radians(), 0.0, 0.0];
        let mut plant = furuta_plant::Plant::new(&cfg, profile, "standard", 1, x0).unwrap();
        let a = default_filter_a(TS);
        let mut history = std::collections::VecDeque::new();
        let (mut z_prev, mut v) = (None::<[f64; 2]>, [0.0; 2]);
        let steps = (seconds / TS) as usize;
        let mut worst_late: f64 = 0.0;
        for k in 0..steps {
            let m = plant.measure();
            if plant.state()[1].abs() > 20f64.to_radians() {
                return None;
            }
            if k + 500 >= steps {
                worst_late = worst_late.max(plant.state()[1].abs());
            }
            history.push_front([m.alpha, m.beta]);
            let z = *history.get(d).unwrap_or(history.back().unwrap());
            history.truncate(d + 1);
            if let Some(p) = z_prev {
                for i in 0..2 {
                    v[i] = a * v[i] + (1.0 - a) * (z[i] - p[i]) / TS;
                }
            }
            z_prev = Some(z);
            let u = kappa * (theta[0] * z[0] + theta[1] * z[1] + theta[2] * v[0] + theta[3] * v[1]);
            plant.step(u).ok()?;
        }
        Some(worst_late)
    }

    #[test]
    fn margins_agree_with_the_nonlinear_plant() {
        // The analysis and the simulator share sign conventions and loop timing: 10 % inside a margin
        // the quantised nonlinear plant stays up (|β| ≤ 4° over the last second, the paper's judge),
        // 10 % outside it does not (it falls, or saturation holds it in a growing oscillation).
        let stays_up = |th, kappa, d| nonlinear_run("nominal", th, kappa, d, 20.0).is_some_and(|b| b <= 4f64.to_radians());
        let m = QubeModel::default();
        let a = default_filter_a(TS);
        let th = lqr_gains(&m, Q, R, true, TS).unwrap();
        let lower = lower_gain_margin(&m, th, 0, TS, a).unwrap().unwrap();
        assert!(stays_up(th, 1.1 * lower, 0));
        assert!(!stays_up(th, 0.9 * lower, 0));
        let d = delay_margin(&m, th, 1.0, TS, a, 60).unwrap().unwrap();
        assert!(stays_up(th, 1.0, d * 9 / 10));
        assert!(!stays_up(th, 1.0, d * 11 / 10 + 1));
    }

    #[test]
    fn wrong_gain_count_is_an_error() {
        let lp = SampledLoop::qube(&QubeModel::default().coefficients(), TS, 0.9).unwrap();
        assert!(matches!(lp.spectral_radius(&[1.0, 2.0], 1.0, 0), Err(AnalysisError::Dimensions { .. })));
    }

    #[test]
    #[ignore = "report, run by hand: cargo test --release -p furuta-analysis -- --ignored --nocapture"]
    fn report_gains_and_margins() {
        let m = QubeModel::default();
        let a = default_filter_a(TS);
        let kc = lqr_gains(&m, Q, R, false, TS).unwrap();
        let kd = lqr_gains(&m, Q, R, true, TS).unwrap();
        println!("continuous LQR θ = {kc:?}");
        println!("discrete   LQR θ = {kd:?}");
        let lin = linearize(&m.coefficients());
        println!("open-loop poles {:?}", lin.a.complex_eigenvalues().as_slice());
        let kcm = DMatrix::from_row_slice(1, 4, &kc);
        println!("continuous closed-loop poles {:?}", (&lin.a + &lin.b * kcm).complex_eigenvalues().as_slice());
        let (ad, bd) = zoh(&lin.a, &lin.b, TS);
        let kdm = DMatrix::from_row_slice(1, 4, &kd);
        let zd = (&ad + &bd * kdm).complex_eigenvalues();
        println!("discrete closed-loop poles (z) {:?}", zd.as_slice());
        println!("  as s = ln z / Ts {:?}", zd.iter().map(|z| z.ln() / TS).collect::<Vec<_>>());
        // A high-gain controller: discrete LQR with heavier state weights and cheap input.
        let high = lqr_gains(&m, [30.0, 300.0, 1.0, 1.0], 0.5, true, TS).unwrap();
        let cases = [
            ("θ_LQR", kd),
            ("0.6 θ_LQR", kd.map(|v| 0.6 * v)),
            ("2 θ_LQR", kd.map(|v| 2.0 * v)),
            ("5 θ_LQR", kd.map(|v| 5.0 * v)),
            ("high LQR", high),
            ("cont. θ", kc),
        ];
        let cfg = furuta_plant::PlantConfig::default();
        let twin = *furuta_plant::Plant::new(&cfg, "twin", "standard", 0, [0.0; 4]).unwrap().coefficients();
        let tl = SampledLoop::qube(&twin, TS, a).unwrap();
        println!(
            "twin (linearised friction F/w), θ_LQR: lower {:?}, upper {:?}, delay {:?}",
            tl.lower_gain_margin(&kd, 0).unwrap(),
            tl.upper_gain_margin(&kd, 0, 20.0).unwrap(),
            tl.delay_margin(&kd, 1.0, 60).unwrap()
        );
        println!(
            "twin: ρ(θ_LQR) = {:.5}; nonlinear twin run, max |β| over the last second of 20 s: {:?}",
            tl.spectral_radius(&kd, 1.0, 1).unwrap(),
            nonlinear_run("twin", kd, 1.0, 0, 20.0)
        );
        for (name, th) in cases {
            let lp = SampledLoop::qube(&m.coefficients(), TS, a).unwrap();
            println!(
                "{name:10} θ = {th:.3?}: ρ(κ=1,d=0) = {:.5}, lower κ* = {:?}, upper κ* = {:?}, delay d* = {:?}",
                lp.spectral_radius(&th, 1.0, 0).unwrap(),
                lp.lower_gain_margin(&th, 0).unwrap(),
                lp.upper_gain_margin(&th, 0, 20.0).unwrap(),
                lp.delay_margin(&th, 1.0, 60).unwrap()
            );
        }
    }
}
