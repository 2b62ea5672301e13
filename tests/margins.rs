//! The evaluator's empirical margins (binary search, 5 runs per level, nonlinear quantised plant)
//! against the analytic margins of the sampled linear loop (eigenvalues of the closed-loop matrix),
//! for four controllers. The bounds are the issue's: delay margin within one sample; lower gain
//! margin at most one grid step below the analytic one and at most 0.08 above it. A finite episode
//! cannot tell a loop that settles slowly from one that diverges slowly, so near the boundary the
//! estimate can miss by a level either way (the LQR's delay margin: 23 samples, analytic 22).

use furuta_e2e::{configs, lqr, scale};
use furuta_evaluator::RobustnessKind;
use furuta_graph::DirectRunner;

struct Case {
    name: &'static str,
    gains: [f64; 4],
}

fn cases() -> Vec<Case> {
    let cfg = configs();
    let lqr = lqr(&cfg);
    let ts = 1.0 / cfg.plant.sample_rate_hz;
    // A high-gain design: ten times the angle weights, a twentieth of the voltage weight.
    let high = furuta_analysis::lqr_gains(&cfg.plant.model, [10.0, 100.0, 0.1, 0.1], 0.5, true, ts).unwrap();
    vec![
        Case { name: "LQR", gains: lqr },
        Case { name: "0.6 x LQR", gains: scale(lqr, 0.6) },
        Case { name: "2 x LQR", gains: scale(lqr, 2.0) },
        Case { name: "high-gain LQR", gains: high },
    ]
}

#[test]
fn empirical_margins_agree_with_the_analytic_ones() {
    let cfg = configs();
    let ts = 1.0 / cfg.plant.sample_rate_hz;
    let a = cfg.controller.filter_coefficient();
    let grid_step = cfg.evaluator.lower_gain_grid.step;
    let d_max = cfg.evaluator.delay_grid.stop as usize;
    let runner = DirectRunner::new(cfg.clone(), "nominal").unwrap();
    let mut failures = Vec::new();
    for case in cases() {
        let analytic_gain =
            furuta_analysis::lower_gain_margin(&cfg.plant.model, case.gains, 0, ts, a).unwrap().expect("stable at kappa = 1");
        let analytic_delay =
            furuta_analysis::delay_margin(&cfg.plant.model, case.gains, 1.0, ts, a, d_max).unwrap().expect("stable at d = 0");
        let gain = runner.evaluate(0, case.gains, RobustnessKind::Gain, "standard").unwrap();
        let delay = runner.evaluate(0, case.gains, RobustnessKind::Delay, "standard").unwrap();
        assert!(gain.stable_nominal && delay.stable_nominal, "{}: nominal loop judged unstable", case.name);
        let empirical_gain = gain.robustness_raw;
        let empirical_delay = (delay.robustness_raw / ts).round() as i64;
        eprintln!(
            "{:<14} kappa_min analytic {:.3} empirical {:.2} | delay analytic {} empirical {} samples",
            case.name, analytic_gain, empirical_gain, analytic_delay, empirical_delay
        );
        if empirical_gain < analytic_gain - grid_step - 1e-9 || empirical_gain > analytic_gain + 0.08 {
            failures.push(format!("{}: kappa_min empirical {empirical_gain} vs analytic {analytic_gain:.4}", case.name));
        }
        if (empirical_delay - analytic_delay as i64).abs() > 1 {
            failures.push(format!("{}: delay margin empirical {empirical_delay} vs analytic {analytic_delay} samples", case.name));
        }
    }
    assert!(failures.is_empty(), "margins disagree:\n{}", failures.join("\n"));
}

#[test]
fn every_case_is_distinct_and_sensible() {
    // Guards the test above against degenerate cases (all margins capped, or equal controllers).
    let cfg = configs();
    let ts = 1.0 / cfg.plant.sample_rate_hz;
    let a = cfg.controller.filter_coefficient();
    let margins: Vec<f64> =
        cases().iter().map(|c| furuta_analysis::lower_gain_margin(&cfg.plant.model, c.gains, 0, ts, a).unwrap().unwrap()).collect();
    for (i, m) in margins.iter().enumerate() {
        assert!(*m > 0.05 && *m < 0.95, "case {i}: analytic kappa_min {m} is at a grid end");
        for n in &margins[i + 1..] {
            assert!((m - n).abs() > 0.02, "cases too alike: {margins:?}");
        }
    }
}
