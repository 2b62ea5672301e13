//! The paper's test protocol for a chosen controller: a few runs in each perturbation scenario,
//! reporting E[R] (with the reward's angles in radians, as the paper's tables), the failure rate
//! (|β| > the failure angle) and the mean failure time over the failed runs.

use furuta_evaluator::{AngleUnit, EpisodeOutcome, EpisodeSpec, EvaluatorConfig, SplitMix64, mix};
use serde::{Deserialize, Serialize};

use crate::{DirectRunner, GraphError};

/// Table I's scenarios (the paper's simulated perturbations): standard, motor noise, sensor noise, +2 g.
pub const TABLE_I_SCENARIOS: &[&str] = &["standard", "motor_noise", "encoder_noise", "mass_2g"];
/// Table II's scenarios (the paper's hardware perturbations): +5 g, +9 g, +10 g with the pendulum
/// 8 cm longer, and +5 g with motor and sensor noise together.
pub const TABLE_II_SCENARIOS: &[&str] = &["mass_5g", "mass_9g", "mass_10g_long", "mass_5g+motor_noise+encoder_noise"];
/// The test scenarios in the paper's order: Table I's, then Table II's.
pub const TEST_SCENARIOS: &[&str] =
    &["standard", "motor_noise", "encoder_noise", "mass_2g", "mass_5g", "mass_9g", "mass_10g_long", "mass_5g+motor_noise+encoder_noise"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRow {
    pub scenario: String,
    pub runs: u32,
    /// Mean return with angles in radians.
    pub expected_return: f64,
    pub failure_rate: f64,
    /// Mean failure time over the failed runs (s); None when none failed.
    pub mean_failure_time: Option<f64>,
    /// Runs whose stability window held.
    pub stable_runs: u32,
}

/// Run `gains` `runs` times in each of `scenarios` (initial states and noise from `seed`).
pub fn scenario_table(
    runner: &DirectRunner,
    gains: [f64; 4],
    scenarios: &[&str],
    runs: u32,
    seed: u64,
) -> Result<Vec<ScenarioRow>, GraphError> {
    let mut runner = runner.clone();
    runner.configs.evaluator.angle_unit = AngleUnit::Rad;
    let specs = scenario_specs(&runner.configs.evaluator, gains, scenarios, runs, seed);
    let outcomes = specs.iter().map(|spec| runner.run_episode(spec, None)).collect::<Result<Vec<_>, _>>()?;
    Ok(scenario_rows(scenarios, runs, &outcomes))
}

/// The episodes of the test protocol, scenario by scenario, `runs` each; judge them with the
/// reward's angles in radians (`AngleUnit::Rad`), as the paper's tables are.
pub fn scenario_specs(ev: &EvaluatorConfig, gains: [f64; 4], scenarios: &[&str], runs: u32, seed: u64) -> Vec<EpisodeSpec> {
    let mut specs = Vec::new();
    for (s, scenario) in scenarios.iter().enumerate() {
        for run in 0..runs {
            // Distinct ids, so that a rig's late samples of one run are never taken for the next.
            let spec = test_spec(ev, gains, scenario, s, run, seed);
            specs.push(EpisodeSpec { episode_id: (s as u32) * runs + run, ..spec });
        }
    }
    specs
}

/// The table of the outcomes of [`scenario_specs`], in its order.
pub fn scenario_rows(scenarios: &[&str], runs: u32, outcomes: &[EpisodeOutcome]) -> Vec<ScenarioRow> {
    scenarios
        .iter()
        .zip(outcomes.chunks(runs.max(1) as usize))
        .map(|(scenario, outcomes)| {
            let returns: Vec<f64> = outcomes.iter().map(|o| o.mean_reward).collect();
            let fail_times: Vec<f64> = outcomes.iter().filter(|o| o.failed).map(|o| o.fail_time).collect();
            ScenarioRow {
                scenario: scenario.to_string(),
                runs,
                expected_return: returns.iter().sum::<f64>() / runs.max(1) as f64,
                failure_rate: fail_times.len() as f64 / runs.max(1) as f64,
                mean_failure_time: (!fail_times.is_empty()).then(|| fail_times.iter().sum::<f64>() / fail_times.len() as f64),
                stable_runs: outcomes.iter().filter(|o| o.stable).count() as u32,
            }
        })
        .collect()
}

/// Run `run` of scenario number `index`: initial state and plant seed from (seed, index, run).
fn test_spec(ev: &EvaluatorConfig, gains: [f64; 4], scenario: &str, index: usize, run: u32, seed: u64) -> EpisodeSpec {
    let range = ev.initial_state_range_deg;
    let key = mix(mix(seed, index as u64), run as u64);
    let mut rng = SplitMix64::new(key);
    EpisodeSpec {
        episode_id: run,
        candidate_id: 0,
        gains,
        kappa: 1.0,
        delay_steps: 0,
        duration: ev.episode_duration,
        failure_angle: ev.failure_angle_deg.to_radians(),
        seed: mix(key, 1),
        scenario: scenario.to_string(),
        initial_state: std::array::from_fn(|i| range[i].to_radians() * (2.0 * rng.next_f64() - 1.0)),
    }
}

/// The table in Markdown.
pub fn scenario_markdown(rows: &[ScenarioRow]) -> String {
    let mut s = String::from("| scenario | E[R] (rad) | failure rate | mean failure time | stable runs |\n|---|---|---|---|---|\n");
    for r in rows {
        let t = r.mean_failure_time.map_or("-".to_string(), |t| format!("{t:.2} s"));
        s.push_str(&format!(
            "| {} | {:.4} | {:.0} % | {t} | {}/{} |\n",
            r.scenario,
            r.expected_return,
            100.0 * r.failure_rate,
            r.stable_runs,
            r.runs
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Configs;

    #[test]
    fn lqr_survives_the_standard_scenario_and_zero_gains_fall() {
        let runner = DirectRunner::new(Configs::load(&[]).unwrap(), "nominal").unwrap();
        let lqr = [0.3458, -19.6811, 0.7866, -1.2414];
        let rows = scenario_table(&runner, lqr, &["standard", "motor_noise"], 5, 1).unwrap();
        assert_eq!(rows[0].failure_rate, 0.0);
        assert_eq!(rows[0].stable_runs, 5);
        // E[R] recomputed from the trajectories by hand: r = −(α² + 10 β² + 8 u²), angles in rad.
        let mut rad = runner.clone();
        rad.configs.evaluator.angle_unit = AngleUnit::Rad;
        let mut sum = 0.0;
        for run in 0..5 {
            let mut trace = Vec::new();
            rad.run_episode(&test_spec(&rad.configs.evaluator, lqr, "motor_noise", 1, run, 1), Some(&mut trace)).unwrap();
            let steps = &trace[..trace.len() - 1]; // the closing sample is not judged
            sum += steps.iter().map(|r| -(r.alpha_measured.powi(2) + 10.0 * r.beta_measured.powi(2) + 8.0 * r.u.powi(2))).sum::<f64>()
                / steps.len() as f64;
        }
        assert!((rows[1].expected_return - sum / 5.0).abs() < 1e-12, "{} vs {}", rows[1].expected_return, sum / 5.0);
        let falling = scenario_table(&runner, [0.0; 4], &["standard"], 3, 1).unwrap();
        assert_eq!(falling[0].failure_rate, 1.0);
        let t = falling[0].mean_failure_time.unwrap();
        // From ≤ 2° the upright pendulum (unstable pole 10.55 rad/s) falls past 20° in well under 1 s.
        assert!(t > 0.05 && t < 1.0, "failure time {t}");
    }

    #[test]
    fn the_episode_list_node_over_the_graph_judges_as_the_direct_runner() {
        // The hardware path of `furuta scenarios --plant qube` (specs as messages, the judgement from
        // the loop's streams) against the direct loop, on the simulated plant: the same rows.
        use furuta_controller::node::ControllerNode;
        use furuta_evaluator::node::EpisodeListNode;
        use furuta_plant::node::PlantNode;
        use furuta_runtime::ComposedExecutor;
        use std::collections::HashMap;
        let configs = Configs::load(&[]).unwrap();
        let runner = DirectRunner::new(configs.clone(), "twin").unwrap();
        let lqr = [0.3458, -19.6811, 0.7866, -1.2414];
        let scenarios = ["standard", "motor_noise", "mass_10g_long"];
        let expected = scenario_table(&runner, lqr, &scenarios, 3, 4).unwrap();
        let mut ev = configs.evaluator.clone();
        ev.angle_unit = AngleUnit::Rad;
        let specs = scenario_specs(&ev, lqr, &scenarios, 3, 4);
        let list = std::rc::Rc::new(std::cell::RefCell::new(EpisodeListNode::new("episodes", ev, specs).unwrap()));
        let mut exec = ComposedExecutor::new();
        let none = HashMap::new();
        exec.add(crate::Shared::boxed(&list), &none).unwrap();
        exec.add(Box::new(ControllerNode::new("controller", configs.controller.clone()).unwrap()), &none).unwrap();
        exec.add(Box::new(PlantNode::new("plant", configs.plant.clone(), "twin", 0).unwrap()), &none).unwrap();
        exec.run(None);
        let list = list.borrow();
        assert_eq!((list.failure.as_deref(), list.faults), (None, 0));
        assert_eq!(scenario_rows(&scenarios, 3, &list.outcomes), expected);
        assert!(expected[2].failure_rate > 0.0 && expected[0].failure_rate == 0.0, "the table tells scenarios apart: {expected:?}");
    }

    #[test]
    fn a_composed_scenario_runs_as_one_written_out_by_hand() {
        // Table II's last scenario by composition, and the same perturbations as one scenario of a
        // parameter file: every trajectory sample must agree bit for bit (noise draws included).
        let mut params = Configs::default_params();
        params
            .add_yaml(
                "plant:\n  ros__parameters:\n    scenarios:\n      by_hand: {motor_noise_std: 0.5, encoder_noise: true, added_mass: 0.005}\n",
                "by hand",
            )
            .unwrap();
        let runner = DirectRunner::new(Configs::from_params(params).unwrap(), "twin").unwrap();
        let lqr = [0.3458, -19.6811, 0.7866, -1.2414];
        let trace = |scenario: &str| {
            let mut spec = test_spec(&runner.configs.evaluator, lqr, scenario, 7, 0, 3);
            spec.scenario = scenario.to_string();
            let mut rows = Vec::new();
            runner.run_episode(&spec, Some(&mut rows)).unwrap();
            rows.iter().map(|r| [r.alpha_measured.to_bits(), r.beta_measured.to_bits(), r.u.to_bits()]).collect::<Vec<_>>()
        };
        let composed = trace("mass_5g+motor_noise+encoder_noise");
        assert!(composed.len() > 100);
        assert_eq!(composed, trace("by_hand"));
        assert_ne!(composed, trace("mass_5g+motor_noise"), "the encoder noise changed nothing");
    }
}
