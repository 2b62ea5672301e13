//! The experiment's table (the paper's Table I or II) from the per-run `test.json` files.

use std::fmt::Write as _;
use std::path::Path;

use furuta_graph::scenarios::ScenarioRow;
use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Kind, Plan, TEST_FILE};

/// One run's tested controller: what `test.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunTest {
    pub method: String,
    pub seed: u64,
    /// How the controller was picked ("elbow of the front", "best performance").
    pub rule: String,
    pub candidate_id: u32,
    pub gains: [f64; 4],
    /// Its normalised objectives in training.
    pub objectives: Vec<f64>,
    pub evaluations: usize,
    pub hypervolume: f64,
    /// The plant profile it was tested on.
    pub test_profile: String,
    /// One row per test scenario (E[R] with angles in radians).
    pub scenarios: Vec<ScenarioRow>,
}

/// One method in one scenario over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRow {
    pub method: String,
    pub scenario: String,
    pub seeds: usize,
    /// Mean over seeds of each controller's E[R] (angles in radians).
    pub expected_return: f64,
    /// Mean over seeds of each controller's failure rate (all seeds run the same number of tests).
    pub failure_rate: f64,
    /// Mean failure time over every failed test run of the method (s); None when none failed.
    pub mean_failure_time: Option<f64>,
    /// Failed test runs out of all test runs.
    pub failures: u32,
    pub runs: u32,
}

/// Per-method rows (mean over seeds) from the runs of one method, scenario by scenario.
pub fn method_rows(method: &str, runs: &[&RunTest], scenarios: &[String]) -> Vec<MethodRow> {
    scenarios
        .iter()
        .map(|scenario| {
            let rows: Vec<&ScenarioRow> = runs.iter().filter_map(|r| r.scenarios.iter().find(|s| &s.scenario == scenario)).collect();
            let n = rows.len().max(1) as f64;
            // A row's failures, exactly: its rate times its runs is a whole number.
            let failures_of = |r: &ScenarioRow| (r.failure_rate * r.runs as f64).round() as u32;
            let failures: u32 = rows.iter().map(|r| failures_of(r)).sum();
            let fail_time_sum: f64 = rows.iter().filter_map(|r| r.mean_failure_time.map(|t| t * failures_of(r) as f64)).sum();
            MethodRow {
                method: method.to_string(),
                scenario: scenario.clone(),
                seeds: rows.len(),
                expected_return: rows.iter().map(|r| r.expected_return).sum::<f64>() / n,
                failure_rate: rows.iter().map(|r| r.failure_rate).sum::<f64>() / n,
                mean_failure_time: (failures > 0).then(|| fail_time_sum / failures as f64),
                failures,
                runs: rows.iter().map(|r| r.runs).sum(),
            }
        })
        .collect()
}

/// The whole table: every finished run and the per-method means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub scenarios: Vec<String>,
    pub methods: Vec<MethodRow>,
    pub runs: Vec<RunTest>,
    /// Planned runs that have no test yet.
    pub missing: Vec<String>,
    /// The Sobol points before the model-based evaluations, as the runs' checkpoints hold them (one
    /// value unless parameter files differ between runs).
    #[serde(default)]
    pub initial_points: std::collections::BTreeSet<usize>,
}

impl Table {
    /// Read every planned run's `test.json` in `out`.
    pub fn load(out: &Path, plan: &Plan) -> Result<Table, ExperimentError> {
        let mut runs = Vec::new();
        let mut missing = Vec::new();
        let mut initial_points = std::collections::BTreeSet::new();
        for (method, seed) in plan.runs() {
            let dir = Plan::run_dir(out, &method, seed);
            if let Some(c) = furuta_graph::train::read_checkpoint(&dir).map_err(|e| ExperimentError::Invalid(e.to_string()))? {
                initial_points.insert(c.optimizer.config.n_init);
            }
            let path = dir.join(TEST_FILE);
            match std::fs::read_to_string(&path) {
                Ok(text) => {
                    let test: RunTest =
                        serde_json::from_str(&text).map_err(|e| ExperimentError::Invalid(format!("{}: {e}", path.display())))?;
                    runs.push(test);
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => missing.push(format!("{method}-seed{seed}")),
                Err(e) => return Err(ExperimentError::io("cannot read", &path, e)),
            }
        }
        let scenarios: Vec<String> = plan.kind.scenarios().iter().map(|s| s.to_string()).collect();
        let methods = plan
            .methods
            .iter()
            .flat_map(|m| {
                let of_method: Vec<&RunTest> = runs.iter().filter(|r| &r.method == m).collect();
                method_rows(m, &of_method, &scenarios)
            })
            .collect();
        Ok(Table { scenarios, methods, runs, missing, initial_points })
    }

    fn row(&self, method: &str, scenario: &str) -> Option<&MethodRow> {
        self.methods.iter().find(|r| r.method == method && r.scenario == scenario)
    }

    fn method_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        for r in &self.methods {
            if !names.contains(&r.method.as_str()) {
                names.push(&r.method);
            }
        }
        names
    }

    /// The table in Markdown: failure rates, E[R] and mean failure times per method (mean over
    /// seeds), the paper's failure rates beside ours, then every seed's controller.
    pub fn markdown(&self, kind: Kind) -> String {
        let mut s = String::new();
        let header = |s: &mut String, first: &str| {
            let _ = writeln!(s, "| {first} | {} |", self.scenarios.join(" | "));
            let _ = writeln!(s, "|---|{}", "---|".repeat(self.scenarios.len()));
        };
        // Where the controllers were tested: the twin, or the card they ran on.
        let plant = match self.runs.first().map(|r| r.test_profile.as_str()) {
            Some(card) if card != kind.test_profile() => format!("Qube ({card})"),
            _ => format!("{} plant", kind.test_profile()),
        };
        let _ = writeln!(s, "Failure rate (|β| > 20°) on the {plant}, mean over seeds (the paper's in brackets):\n");
        header(&mut s, "method");
        for m in self.method_names() {
            let paper = kind.paper_failure_rates(m);
            let cells: Vec<String> = self
                .scenarios
                .iter()
                .enumerate()
                .map(|(i, sc)| {
                    let ours = self.row(m, sc).map_or("-".to_string(), |r| format!("{:.0} %", 100.0 * r.failure_rate));
                    match paper {
                        Some(p) => format!("{ours} ({:.0} %)", p[i]),
                        None => ours,
                    }
                })
                .collect();
            let seeds = self.row(m, &self.scenarios[0]).map_or(0, |r| r.seeds);
            let _ = writeln!(s, "| {m} ({seeds} seeds) | {} |", cells.join(" | "));
        }
        let _ = writeln!(s, "\nE[R] (reward angles in radians), mean over seeds:\n");
        header(&mut s, "method");
        for m in self.method_names() {
            let cells: Vec<String> =
                self.scenarios.iter().map(|sc| self.row(m, sc).map_or("-".to_string(), |r| format!("{:.4}", r.expected_return))).collect();
            let _ = writeln!(s, "| {m} | {} |", cells.join(" | "));
        }
        let _ = writeln!(s, "\nMean failure time over the failed runs (failed / all test runs):\n");
        header(&mut s, "method");
        for m in self.method_names() {
            let cells: Vec<String> = self
                .scenarios
                .iter()
                .map(|sc| match self.row(m, sc) {
                    Some(r) => {
                        format!("{} ({}/{})", r.mean_failure_time.map_or("-".to_string(), |t| format!("{t:.2} s")), r.failures, r.runs)
                    }
                    None => "-".into(),
                })
                .collect();
            let _ = writeln!(s, "| {m} | {} |", cells.join(" | "));
        }
        let _ = writeln!(s, "\nEvery controller (failure rate per scenario):\n");
        let _ = writeln!(s, "| method | seed | candidate | θ | objectives | {} |", self.scenarios.join(" | "));
        let _ = writeln!(s, "|---|---|---|---|---|{}", "---|".repeat(self.scenarios.len()));
        for r in &self.runs {
            let g = r.gains;
            let ys: Vec<String> = r.objectives.iter().map(|y| format!("{y:.3}")).collect();
            let cells: Vec<String> = self
                .scenarios
                .iter()
                .map(|sc| r.scenarios.iter().find(|x| &x.scenario == sc).map_or("-".into(), |x| format!("{:.0} %", 100.0 * x.failure_rate)))
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | [{:.3}, {:.3}, {:.3}, {:.3}] | {} | {} |",
                r.method,
                r.seed,
                r.candidate_id,
                g[0],
                g[1],
                g[2],
                g[3],
                ys.join(", "),
                cells.join(" | ")
            );
        }
        if !self.missing.is_empty() {
            let _ = writeln!(s, "\nNot finished yet: {}.", self.missing.join(", "));
        }
        s
    }

    /// One line per method and scenario (means over seeds), then one per run and scenario.
    pub fn csv(&self) -> String {
        let mut s =
            String::from("level,method,seed,scenario,expected_return_rad,failure_rate,mean_failure_time_s,failures,runs,candidate_id\n");
        let t = |t: Option<f64>| t.map_or(String::new(), |t| t.to_string());
        for r in &self.methods {
            let _ = writeln!(
                s,
                "method,{},,{},{},{},{},{},{},",
                r.method,
                r.scenario,
                r.expected_return,
                r.failure_rate,
                t(r.mean_failure_time),
                r.failures,
                r.runs
            );
        }
        for run in &self.runs {
            for x in &run.scenarios {
                let _ = writeln!(
                    s,
                    "run,{},{},{},{},{},{},{},{},{}",
                    run.method,
                    run.seed,
                    x.scenario,
                    x.expected_return,
                    x.failure_rate,
                    t(x.mean_failure_time),
                    (x.failure_rate * x.runs as f64).round(),
                    x.runs,
                    run.candidate_id
                );
            }
        }
        s
    }

    /// The experiment's page.
    pub fn summary(&self, plan: &Plan, figures: &[String], elapsed_s: Option<f64>) -> String {
        let mut s = String::new();
        let kind = plan.kind;
        let title = match (kind, plan.qube_rigs) {
            (Kind::Sim2real, _) => "Table I: trained in simulation, tested on the hardware twin",
            (Kind::Hardware, None) => "Table II: trained and tested on the hardware twin (standing in for the Qube)",
            (Kind::Hardware, Some(_)) => "Table II: trained and tested on the Qube",
        };
        // Where the runs were tested (the card, on the Qube), from their tests.
        let tested_on = match plan.qube_rigs {
            Some(_) => self.runs.first().map_or_else(|| "the Qube".to_string(), |r| format!("the Qube, {}", r.test_profile)),
            None => format!("{} plant", kind.test_profile()),
        };
        let trained_on = match plan.qube_rigs {
            Some(1) => "the Qube (card id 0)".to_string(),
            Some(n) => format!("the Qube ({n} at once, card ids 0 … {})", n - 1),
            None => format!("{} plant", kind.train_profile()),
        };
        let _ = writeln!(s, "# Experiment {}: {title}\n", kind.name());
        let _ = writeln!(s, "| | |\n|---|---|");
        let _ = writeln!(s, "| methods | {} |", plan.methods.join(", "));
        let _ = writeln!(s, "| seeds | {:?} |", plan.seeds);
        let spread = plan.spread.as_ref().map(|n| format!(" (each episode drawn from spread `{n}`)")).unwrap_or_default();
        let sobol = match self.initial_points.iter().map(|n| n.to_string()).collect::<Vec<_>>().as_slice() {
            [] => "Sobol points".to_string(),
            [n] => format!("{n} Sobol"),
            several => format!("{} Sobol (the runs differ)", several.join(" or ")),
        };
        let _ = writeln!(s, "| training | {trained_on}{spread}, {sobol} + {} model-based evaluations each |", plan.iterations);
        let _ = writeln!(
            s,
            "| test | {tested_on}, {} runs per scenario, controller: elbow of the front (scalar BO: best performance) |",
            plan.test_runs
        );
        if !plan.configs.is_empty() {
            let names: Vec<String> = plan.configs.iter().map(|c| c.display().to_string()).collect();
            let _ = writeln!(s, "| parameter files | {} |", names.join(", "));
        }
        let _ = writeln!(s, "| recorded | `--record {}` |", plan.record);
        if let Some(t) = elapsed_s {
            let _ = writeln!(s, "| wall time of this invocation | {t:.0} s |");
        }
        let _ = writeln!(s);
        s.push_str(&self.markdown(kind));
        if !figures.is_empty() {
            let _ = writeln!(s, "\n## Fronts\n");
            for f in figures {
                let _ = writeln!(s, "![{f}]({f})\n");
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(scenario: &str, runs: u32, failed: &[f64], expected_return: f64) -> ScenarioRow {
        ScenarioRow {
            scenario: scenario.into(),
            runs,
            expected_return,
            failure_rate: failed.len() as f64 / runs as f64,
            mean_failure_time: (!failed.is_empty()).then(|| failed.iter().sum::<f64>() / failed.len() as f64),
            stable_runs: runs - failed.len() as u32,
        }
    }

    fn test(seed: u64, rows: Vec<ScenarioRow>) -> RunTest {
        RunTest {
            method: "mobo-gm".into(),
            seed,
            rule: "elbow".into(),
            candidate_id: 1,
            gains: [0.0; 4],
            objectives: vec![],
            evaluations: 0,
            hypervolume: 0.0,
            test_profile: "twin".into(),
            scenarios: rows,
        }
    }

    #[test]
    fn failure_time_is_pooled_over_failed_runs_and_rates_averaged_over_seeds() {
        // Seed 0: 2 of 5 fail at 1 s and 2 s; seed 1: 1 of 5 fails at 4 s; seed 2: none.
        let a = test(0, vec![row("standard", 5, &[1.0, 2.0], -0.5)]);
        let b = test(1, vec![row("standard", 5, &[4.0], -0.2)]);
        let c = test(2, vec![row("standard", 5, &[], -0.05)]);
        let rows = method_rows("mobo-gm", &[&a, &b, &c], &["standard".into()]);
        let r = &rows[0];
        assert_eq!((r.seeds, r.failures, r.runs), (3, 3, 15));
        assert!((r.failure_rate - (0.4 + 0.2 + 0.0) / 3.0).abs() < 1e-12);
        // Pooled: (1 + 2 + 4) / 3, not the mean of the per-seed means (1.5 and 4).
        assert!((r.mean_failure_time.unwrap() - 7.0 / 3.0).abs() < 1e-12);
        assert!((r.expected_return - (-0.75 / 3.0)).abs() < 1e-12);
        let none = method_rows("mobo-gm", &[&c], &["standard".into()]);
        assert_eq!(none[0].mean_failure_time, None);
    }
}
