//! `furuta bench rigtime`: where an evaluation's rig time goes. A fixed set of candidates is
//! evaluated on the unpaced twin (the realtime rig's bridge, reset and law with the clock taken
//! out: rig-seconds as a realtime rig spends them, deterministic, in seconds of CPU), and the rig
//! time is split by phase: performance episodes, the margin search's nominal level, its bisection
//! levels, the re-check, and the resets. `--json` adds every candidate's verdict, so that two
//! configs (say one of `config/ablations/`) can be compared on the same candidates. Prints figures;
//! asserts nothing.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use furuta_evaluator::{EvaluationReport, Phase, SplitMix64};
use furuta_qube::unpaced::UnpacedRig;

use crate::common::{Robustness, SimArgs};

#[derive(Debug, Args)]
pub struct BenchRigtimeArgs {
    #[command(flatten)]
    sim: SimArgs,
    /// Candidates drawn uniformly from the optimiser's gain box (seeded by --seed), unless --from.
    #[arg(long, default_value_t = 20)]
    candidates: u32,
    /// Draw the candidates with this seed instead of --seed, so that the same candidates can be
    /// evaluated under another --seed (or config), or another set drawn under the same one.
    #[arg(long, value_name = "SEED")]
    candidate_seed: Option<u64>,
    /// Evaluate the observations of this run directory instead (its checkpoint's gains, in order):
    /// the candidates a real training proposed.
    #[arg(long, value_name = "RUN_DIR")]
    from: Option<PathBuf>,
    /// Take at most this many of them.
    #[arg(long)]
    max: Option<usize>,
    /// The robustness search; default: the config's.
    #[arg(long, value_enum)]
    robustness: Option<Robustness>,
    /// The scenario every episode runs in; its mass is taped on the twin and the reset's model
    /// carries it.
    #[arg(long, default_value = "standard")]
    scenario: String,
    /// Print one JSON object (totals and every candidate's verdict).
    #[arg(long)]
    json: bool,
}

/// Rig-seconds by where they went.
#[derive(Debug, Default, Clone, serde::Serialize)]
struct Breakdown {
    performance_s: f64,
    nominal_level_s: f64,
    bisection_s: f64,
    recheck_s: f64,
    reset_s: f64,
    rig_s: f64,
    episodes: u32,
}

impl Breakdown {
    fn of(report: &EvaluationReport, ts: f64) -> Self {
        let mut b = Breakdown { reset_s: report.reset_time, episodes: report.episodes, ..Default::default() };
        for r in &report.records {
            let s = f64::from(r.outcome.steps) * ts;
            match r.phase {
                Phase::Performance => b.performance_s += s,
                Phase::Search if r.spec.kappa == 1.0 && r.spec.delay_steps == 0 => b.nominal_level_s += s,
                Phase::Search => b.bisection_s += s,
                Phase::Recheck => b.recheck_s += s,
            }
        }
        b.rig_s = report.episode_time + report.reset_time;
        b
    }

    fn add(&mut self, o: &Breakdown) {
        self.performance_s += o.performance_s;
        self.nominal_level_s += o.nominal_level_s;
        self.bisection_s += o.bisection_s;
        self.recheck_s += o.recheck_s;
        self.reset_s += o.reset_s;
        self.rig_s += o.rig_s;
        self.episodes += o.episodes;
    }
}

pub fn run(args: &BenchRigtimeArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let profile = args.sim.simulated()?;
    let bridge: furuta_qube::BridgeConfig = configs.params.node("qube")?;
    let kind = args.robustness.map_or(configs.evaluator.robustness_kind, Into::into);
    configs.plant.scenario(&args.scenario).map_err(|e| crate::common::input_error(format!("--scenario: {e}")))?;
    let gains: Vec<[f64; 4]> = match &args.from {
        Some(dir) => furuta_graph::train::load_checkpoint(dir)?.observations.iter().map(|o| o.gains).collect(),
        None => {
            let bounds = furuta_graph::train::optimizer_config(&configs)?.bounds;
            // A stream of its own (not the evaluator's initial states), fixed by the seed.
            let mut rng = SplitMix64::new(args.candidate_seed.unwrap_or(configs.evaluator.seed) ^ 0x5eed_0fc4);
            (0..args.candidates).map(|_| std::array::from_fn(|i| bounds[i][0] + (bounds[i][1] - bounds[i][0]) * rng.next_f64())).collect()
        }
    };
    let gains = &gains[..args.max.unwrap_or(usize::MAX).min(gains.len())];
    let ts = configs.evaluator.sample_period();
    let mut rig =
        UnpacedRig::new(&configs.plant, profile, bridge.clone(), &configs.evaluator, configs.controller.clone(), configs.evaluator.seed)?;
    let mut stopped = 0;
    let mut resets: Vec<f64> = Vec::new();
    let started = Instant::now();
    let mut total = Breakdown::default();
    let mut verdicts = Vec::new();
    for (i, g) in gains.iter().enumerate() {
        let report = match rig.evaluate(&configs.evaluator, i as u32, *g, kind, &args.scenario) {
            Ok(report) => report,
            Err(e) => {
                resets.append(&mut rig.resets);
                // A rig that stopped (failed resets) is a figure too: counted, and a fresh rig goes on.
                eprintln!("candidate {i}: the rig stopped: {e}");
                stopped += 1;
                rig = UnpacedRig::new(&configs.plant, profile, bridge.clone(), &configs.evaluator, configs.controller.clone(), i as u64)?;
                continue;
            }
        };
        resets.append(&mut rig.resets);
        let b = Breakdown::of(&report, ts);
        total.add(&b);
        verdicts.push(serde_json::json!({
            "candidate": i,
            "gains": g,
            "performance": report.performance,
            "robustness": report.robustness,
            "margins": report.margins,
            "stable_nominal": report.stable_nominal,
            "outlier": report.outlier,
            "rig_time": b,
        }));
    }
    // Per completed evaluation (a stopped one's episodes are not in the totals).
    let n = (gains.len() - stopped).max(1) as f64;
    // percentile() sorts in place (nearest rank; 0 for none): the 100th is the longest.
    let (p50, p90, max) = {
        let mut r = resets.clone();
        let mut at = |p| furuta_runtime::ticker::percentile(&mut r, p);
        (at(50.0), at(90.0), at(100.0))
    };
    let cpu_s = started.elapsed().as_secs_f64();
    if args.json {
        let out = serde_json::json!({
            "candidates": gains.len(),
            "rig_stopped": stopped,
            "robustness": kind.as_str(),
            "scenario": args.scenario,
            "total": total,
            "per_evaluation_rig_s": total.rig_s / n,
            "resets": {"count": resets.len(), "p50_s": p50, "p90_s": p90, "max_s": max},
            "wall_s": cpu_s,
            "verdicts": verdicts,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "rig time of {} completed evaluations of {} (robustness {}, scenario {}) on the unpaced {profile} with resets:",
        gains.len() - stopped,
        gains.len(),
        kind.as_str(),
        args.scenario
    );
    let row = |name: &str, s: f64| {
        println!("  {name:<28} {:>9.1} rig-s  {:>7.1} per evaluation  {:>5.1} %", s, s / n, 100.0 * s / total.rig_s.max(1e-12))
    };
    row("performance episodes", total.performance_s);
    row("search: nominal level", total.nominal_level_s);
    row("search: bisection levels", total.bisection_s);
    row("re-check", total.recheck_s);
    row("resets", total.reset_s);
    row("total", total.rig_s);
    println!("  episodes: {} ({:.1} per evaluation)", total.episodes, f64::from(total.episodes) / n);
    println!("  resets: {} of them, p50 {:.2} s, p90 {:.2} s, max {:.2} s", resets.len(), p50, p90, max);
    println!("  evaluations the rig stopped in (failed resets): {stopped}");
    println!("  computed in {cpu_s:.1} s of wall time");
    Ok(())
}
