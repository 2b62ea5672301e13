//! `furuta bench mobo`: the optimiser on BoTorch's standard problems, reporting the
//! hypervolume after every evaluation and the time per iteration (fit and acquisition).
//!
//! BoTorch's problems are minimised; here every objective is negated (maximised) with
//! the reference point negated too, and each output is standardised before the GP fit.

use crate::config::{Method, OptimizerConfig, PendingStrategy, Scalarization};
use crate::error::{OptError, Result};
use crate::model::ModelKind;
use crate::optimizer::Optimizer;
use crate::pareto::hypervolume;
use crate::problems::Problem;
use serde::Serialize;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchMethod {
    /// ICM GP + closed-form EHVI (marginals).
    Ehi,
    /// ICM GP + QMC EHVI on the joint posterior.
    EhiCorrelated,
    /// GP + EI on a ParEGO (augmented Chebyshev) scalarisation with random weights.
    Ei,
    /// Scrambled Sobol search.
    Sobol,
}

impl FromStr for BenchMethod {
    type Err = OptError;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "ehi" => BenchMethod::Ehi,
            "ehi-correlated" => BenchMethod::EhiCorrelated,
            "ei" => BenchMethod::Ei,
            "sobol" => BenchMethod::Sobol,
            o => return Err(OptError::Config(format!("unknown method `{o}` (ehi | ehi-correlated | ei | sobol)"))),
        })
    }
}

impl FromStr for ModelKind {
    type Err = OptError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "icm" => Ok(ModelKind::Icm),
            "independent" => Ok(ModelKind::Independent),
            o => Err(OptError::Config(format!("unknown model `{o}` (icm | independent)"))),
        }
    }
}

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub problem: Problem,
    /// Model-based iterations after the initial design.
    pub iters: usize,
    pub init: usize,
    pub seed: u64,
    pub method: BenchMethod,
    pub model: ModelKind,
    /// Evaluations run at once (rigs). With more than 1 the optimiser proposes while the others
    /// are still out (its Kriging believer); evaluations take equal time, so they come back in
    /// the order they were sent.
    pub rigs: usize,
    /// The hyperparameter refit schedule (`fit.refit_every`, `fit.refit_every_point_below`);
    /// `None`: the shipped default.
    pub refit: Option<(usize, usize)>,
    /// How suggestions take the pending points into account, and with how many fantasies;
    /// `None`: the shipped default.
    pub pending: Option<(PendingStrategy, usize)>,
}

/// One line of output per evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRecord {
    pub problem: String,
    pub method: &'static str,
    pub seed: u64,
    pub evaluation: usize,
    pub hypervolume: f64,
    /// Time of the fit and of the acquisition that produced this point (0 for Sobol points).
    pub fit_s: f64,
    pub acq_s: f64,
    pub x: Vec<f64>,
    /// Objective values as BoTorch defines them (minimised).
    pub y: Vec<f64>,
    #[serde(rename = "final", skip_serializing_if = "std::ops::Not::not")]
    pub is_final: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_hypervolume: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchSummary {
    pub final_hypervolume: f64,
    pub max_hypervolume: f64,
    pub mean_fit_s: f64,
    pub mean_acq_s: f64,
}

fn method_name(m: BenchMethod) -> &'static str {
    match m {
        BenchMethod::Ehi => "ehi",
        BenchMethod::EhiCorrelated => "ehi-correlated",
        BenchMethod::Ei => "ei",
        BenchMethod::Sobol => "sobol",
    }
}

/// The optimiser configuration the benchmark uses for a problem and method.
pub fn bench_config(o: &BenchOptions) -> OptimizerConfig {
    let mut c = OptimizerConfig {
        method: match o.method {
            BenchMethod::Ehi | BenchMethod::EhiCorrelated => Method::Mobo,
            BenchMethod::Ei => Method::ScalarBo,
            BenchMethod::Sobol => Method::Sobol,
        },
        n_init: o.init,
        iterations: o.iters,
        seed: o.seed,
        bounds: vec![[0.0, 1.0]; o.problem.dim()],
        objectives: o.problem.objectives(),
        reference_point: o.problem.reference_point().iter().map(|v| -v).collect(),
        model: o.model,
        scalarization: Scalarization::Chebyshev,
        ..OptimizerConfig::default()
    };
    c.acquisition.correlated = o.method == BenchMethod::EhiCorrelated;
    if let Some((strategy, fantasies)) = o.pending {
        c.acquisition.pending = strategy;
        c.acquisition.fantasies = fantasies;
    }
    if let Some((every, below)) = o.refit {
        c.fit.refit_every = every;
        c.fit.refit_every_point_below = below;
    }
    c
}

/// Run one benchmark; `on_eval` sees every evaluation as it happens.
pub fn run<F: FnMut(&EvalRecord)>(o: &BenchOptions, mut on_eval: F) -> Result<BenchSummary> {
    let cfg = bench_config(o);
    let reference = cfg.reference_point.clone();
    let mut opt = Optimizer::new(cfg)?;
    let total = o.init + o.iters;
    let mut neg: Vec<Vec<f64>> = Vec::with_capacity(total);
    let (mut fit_sum, mut acq_sum, mut model_iters) = (0.0, 0.0, 0usize);
    let mut hv = 0.0;
    // Sent and not yet back, oldest first, with the timing of the suggestion that made each.
    let mut out: std::collections::VecDeque<(Vec<f64>, crate::IterTiming)> = std::collections::VecDeque::new();
    let mut sent = 0;
    for k in 0..total {
        while sent < total && out.len() < o.rigs.max(1) {
            let pending: Vec<Vec<f64>> = out.iter().map(|(x, _)| x.clone()).collect();
            let x = opt.suggest_with_pending(&pending)?;
            out.push_back((x, opt.last_timing()));
            sent += 1;
        }
        let (x, t) = out.pop_front().expect("one is out");
        let y = o.problem.evaluate(&x);
        let yn: Vec<f64> = y.iter().map(|v| -v).collect();
        opt.observe(&x, &yn)?;
        neg.push(yn);
        hv = hypervolume(&neg, &reference);
        if k >= o.init && o.method != BenchMethod::Sobol {
            fit_sum += t.fit_s;
            acq_sum += t.acq_s;
            model_iters += 1;
        }
        let last = k + 1 == total;
        on_eval(&EvalRecord {
            problem: o.problem.name(),
            method: method_name(o.method),
            seed: o.seed,
            evaluation: k + 1,
            hypervolume: hv,
            fit_s: t.fit_s,
            acq_s: t.acq_s,
            x,
            y,
            is_final: last,
            max_hypervolume: last.then(|| o.problem.max_hypervolume()),
        });
    }
    let per = model_iters.max(1) as f64;
    Ok(BenchSummary {
        final_hypervolume: hv,
        max_hypervolume: o.problem.max_hypervolume(),
        mean_fit_s: fit_sum / per,
        mean_acq_s: acq_sum / per,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_have_the_promised_keys_and_a_final_marker() {
        let o = BenchOptions {
            problem: Problem::BraninCurrin,
            iters: 2,
            init: 4,
            seed: 1,
            method: BenchMethod::Ehi,
            model: ModelKind::Icm,
            rigs: 1,
            refit: None,
            pending: None,
        };
        let mut lines = vec![];
        let s = run(&o, |r| lines.push(serde_json::to_value(r).unwrap())).unwrap();
        assert_eq!(lines.len(), 6);
        for (i, l) in lines.iter().enumerate() {
            for key in ["evaluation", "hypervolume", "fit_s", "acq_s"] {
                assert!(l.get(key).is_some(), "line {i} lacks {key}");
            }
            assert_eq!(l["final"].as_bool().unwrap_or(false), i == 5);
        }
        // Hypervolume never decreases, and matches an independent recount at the end.
        let hv: Vec<f64> = lines.iter().map(|l| l["hypervolume"].as_f64().unwrap()).collect();
        assert!(hv.windows(2).all(|w| w[1] >= w[0]));
        let ys: Vec<Vec<f64>> = lines.iter().map(|l| l["y"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()).collect();
        // Minimisation HV by a fine-grid count over [0, 18] x [0, 6].
        let (nx, ny) = (1800, 600);
        let mut cells = 0usize;
        for i in 0..nx {
            for j in 0..ny {
                let (cx, cy) = ((i as f64 + 0.5) * 18.0 / nx as f64, (j as f64 + 0.5) * 6.0 / ny as f64);
                if ys.iter().any(|y| y[0] <= cx && y[1] <= cy) {
                    cells += 1;
                }
            }
        }
        let approx = cells as f64 * (18.0 / nx as f64) * (6.0 / ny as f64);
        assert!((approx - s.final_hypervolume).abs() < 0.05 * s.final_hypervolume.max(1.0), "{approx} vs {}", s.final_hypervolume);
        assert!(lines[4]["fit_s"].as_f64().unwrap() > 0.0);
    }
}
