//! The paper's experiments as commands (`furuta experiment sim2real | hardware`): every method ×
//! seed trained as an independent `furuta train` process (several at once), each run's controller
//! picked as the paper picks it, tested on the hardware twin, and the tables and figures of the
//! paper written from the per-run files.
//!
//! Layout of an experiment directory:
//! ```text
//! experiment.json             the plan (kind, methods, seeds, iterations, configs): --resume reads it
//! runs/<method>-seed<S>/      one training run directory (checkpoint, observations, bag, train.log)
//!     test.json               its controller and its test table: a run with this file is finished
//! table.md / .csv / .json     the table (per method: mean over seeds; and per seed)
//! fronts-<method>.svg / .png  each robust method's fronts, one panel per seed
//! summary.md                  the page: plan, table beside the paper's, figures, time
//! ```

mod figures;
mod run;
mod stroke_font;
mod table;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use figures::{fronts_svg, svg_to_png};
pub use run::{Picked, Rule, RunOutcome, TestOptions, pick, retest, run_experiment, test_run, training_finished, write_test};
pub use table::{MethodRow, RunTest, Table, method_rows};

/// Which of the paper's experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// Table I and Figs 2–3: trained on the nominal model, tested on the hardware twin in the
    /// paper's simulated perturbations.
    Sim2real,
    /// Table II: trained on the hardware (the twin stands in for the Qube), 70 iterations, tested
    /// there with the paper's hardware perturbations.
    Hardware,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sim2real => "sim2real",
            Kind::Hardware => "hardware",
        }
    }

    pub fn default_methods(self) -> &'static [&'static str] {
        match self {
            Kind::Sim2real => &["scalar-bo", "mobo-dm", "mobo-gm"],
            Kind::Hardware => &["scalar-bo", "mobo-gm"],
        }
    }

    pub fn default_iterations(self) -> usize {
        match self {
            Kind::Sim2real => 200,
            Kind::Hardware => 70,
        }
    }

    /// The plant profile the trainings run on.
    pub fn train_profile(self) -> &'static str {
        match self {
            Kind::Sim2real => "nominal",
            Kind::Hardware => "twin",
        }
    }

    /// The plant the controllers are tested on: always the hardware twin (held-out hardware).
    pub fn test_profile(self) -> &'static str {
        "twin"
    }

    pub fn scenarios(self) -> &'static [&'static str] {
        match self {
            Kind::Sim2real => furuta_graph::scenarios::TABLE_I_SCENARIOS,
            Kind::Hardware => furuta_graph::scenarios::TABLE_II_SCENARIOS,
        }
    }

    /// The paper's failure rates (%) for this table, per method, in `scenarios()` order (Table I:
    /// hardware, mean of 5 controllers per method; Table II: trained on hardware).
    pub fn paper_failure_rates(self, method: &str) -> Option<[f64; 4]> {
        match (self, method) {
            (Kind::Sim2real, "scalar-bo") => Some([80.0, 80.0, 80.0, 100.0]),
            (Kind::Sim2real, "mobo-dm") => Some([32.0, 20.0, 20.0, 84.0]),
            (Kind::Sim2real, "mobo-gm") => Some([0.0, 0.0, 0.0, 0.0]),
            (Kind::Hardware, "scalar-bo") => Some([0.0, 100.0, 100.0, 0.0]),
            (Kind::Hardware, "mobo-gm") => Some([0.0, 0.0, 0.0, 0.0]),
            _ => None,
        }
    }
}

impl std::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sim2real" => Ok(Kind::Sim2real),
            "hardware" => Ok(Kind::Hardware),
            other => Err(format!("unknown experiment `{other}`; known: sim2real, hardware")),
        }
    }
}

/// Everything an experiment is: written to `experiment.json` at the start, so that `--resume`
/// continues it exactly as planned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub kind: Kind,
    pub methods: Vec<String>,
    pub seeds: Vec<u64>,
    /// Model-based iterations of every training (after the Sobol design).
    pub iterations: usize,
    /// Test runs per scenario for each controller (the paper: 5).
    pub test_runs: u32,
    /// What each training records (`furuta train --record`).
    pub record: String,
    /// Parameter files given to every training (absolute paths), e.g. an ablation's setting.
    pub configs: Vec<PathBuf>,
    /// The parameter spread every training draws its plants from (`furuta train --spread`); none
    /// when absent (also in plans written before spreads existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spread: Option<String>,
    /// The hardware experiment on this many Qubes (`--plant qube --rigs N`: card ids 0 … N−1,
    /// every training on all of them, then the tests on the first, guided); absent: on the twin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qube_rigs: Option<u32>,
}

pub const PLAN_FILE: &str = "experiment.json";
pub const TEST_FILE: &str = "test.json";

impl Plan {
    /// The run directory of one method and seed.
    pub fn run_dir(out: &Path, method: &str, seed: u64) -> PathBuf {
        out.join("runs").join(format!("{method}-seed{seed}"))
    }

    /// Every (method, seed) of the plan, methods outermost.
    pub fn runs(&self) -> Vec<(String, u64)> {
        self.methods.iter().flat_map(|m| self.seeds.iter().map(move |&s| (m.clone(), s))).collect()
    }

    pub fn load(out: &Path) -> Result<Plan, ExperimentError> {
        let path = out.join(PLAN_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| ExperimentError::io("cannot read", &path, e))?;
        serde_json::from_str(&text).map_err(|e| ExperimentError::Invalid(format!("{}: {e}", path.display())))
    }

    pub fn save(&self, out: &Path) -> Result<(), ExperimentError> {
        std::fs::create_dir_all(out).map_err(|e| ExperimentError::io("cannot create", out, e))?;
        let path = out.join(PLAN_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(self).expect("plain data"))
            .map_err(|e| ExperimentError::io("cannot write", &path, e))
    }

    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |m: String| Err(ExperimentError::Invalid(m));
        if self.methods.is_empty() || self.seeds.is_empty() {
            return bad("an experiment needs at least one method and one seed".into());
        }
        for m in &self.methods {
            m.parse::<furuta_graph::TrainMethod>().map_err(ExperimentError::Invalid)?;
        }
        if let Some(m) = self.methods.iter().enumerate().find_map(|(i, m)| self.methods[..i].contains(m).then_some(m)) {
            return bad(format!("method {m} is listed twice"));
        }
        if self.test_runs == 0 {
            return bad("--test-runs must be at least 1".into());
        }
        self.record.parse::<furuta_graph::Record>().map_err(ExperimentError::Invalid)?;
        if self.spread.is_some() && self.kind.train_profile() != "nominal" {
            return bad(format!(
                "--spread: the {} experiment trains on the hardware (the twin stands for it), which no spread changes",
                self.kind.name()
            ));
        }
        match self.qube_rigs {
            Some(_) if self.kind != Kind::Hardware => return bad("--plant qube: only the hardware experiment runs on the Qube".into()),
            Some(0) => return bad("--rigs must be at least 1".into()),
            _ => {}
        }
        for c in &self.configs {
            if !c.is_file() {
                return bad(format!("parameter file {} does not exist", c.display()));
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// Bad plan or arguments (the user's input).
    #[error("{0}")]
    Invalid(String),
    #[error("{what} {path}: {source}")]
    Io { what: &'static str, path: String, source: std::io::Error },
    #[error(transparent)]
    Graph(#[from] furuta_graph::GraphError),
    /// Some trainings failed; the others finished and the experiment can be resumed.
    #[error("{failed} of {total} runs failed (the rest are kept; fix the cause and --resume): {details}")]
    RunsFailed { failed: usize, total: usize, details: String },
}

impl ExperimentError {
    fn io(what: &'static str, path: &Path, source: std::io::Error) -> Self {
        ExperimentError::Io { what, path: path.display().to_string(), source }
    }
}

/// The table from the per-run files in `out`, written as table.md, table.csv and table.json.
pub fn write_tables(out: &Path, plan: &Plan) -> Result<Table, ExperimentError> {
    let table = Table::load(out, plan)?;
    for (name, text) in [
        ("table.md", table.markdown(plan.kind)),
        ("table.csv", table.csv()),
        ("table.json", serde_json::to_string_pretty(&table).expect("plain data")),
    ] {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| ExperimentError::io("cannot write", &path, e))?;
    }
    Ok(table)
}

/// Write the experiment's outputs (table, figures, summary) from the per-run files in `out`.
pub fn write_outputs(out: &Path, plan: &Plan, elapsed_s: Option<f64>) -> Result<Table, ExperimentError> {
    let table = write_tables(out, plan)?;
    let write = |name: &str, text: &str| {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| ExperimentError::io("cannot write", &path, e))
    };
    let mut figures = Vec::new();
    for method in &plan.methods {
        if method == "scalar-bo" {
            continue;
        }
        let runs: Vec<&RunTest> = table.runs.iter().filter(|r| &r.method == method).collect();
        let svg = fronts_svg(out, method, &runs)?;
        let svg_name = format!("fronts-{method}.svg");
        write(&svg_name, &svg)?;
        let png_path = out.join(format!("fronts-{method}.png"));
        svg_to_png(&svg, &png_path)?;
        figures.push(svg_name);
    }
    write("summary.md", &table.summary(plan, &figures, elapsed_s))?;
    Ok(table)
}
