//! The standard multi-objective test problems exactly as BoTorch defines them
//! (botorch/test_functions/multi_objective.py): minimisation, inputs in [0, 1]^d.

use crate::error::{OptError, Result};
use std::f64::consts::PI;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Problem {
    BraninCurrin,
    Dtlz2 { dim: usize },
    Zdt1 { dim: usize },
}

impl Problem {
    /// `branin-currin`, `dtlz2` or `zdt1`; the dimension defaults to 2 / 4 / 4.
    pub fn parse(name: &str, dim: Option<usize>) -> Result<Self> {
        let p = match name {
            "branin-currin" | "branincurrin" => {
                if dim.is_some_and(|d| d != 2) {
                    return Err(OptError::Config("branin-currin has dimension 2".into()));
                }
                Problem::BraninCurrin
            }
            "dtlz2" => Problem::Dtlz2 { dim: dim.unwrap_or(4) },
            "zdt1" => Problem::Zdt1 { dim: dim.unwrap_or(4) },
            other => return Err(OptError::Config(format!("unknown problem `{other}` (branin-currin | dtlz2 | zdt1)"))),
        };
        match p {
            Problem::Dtlz2 { dim } if dim <= 2 => Err(OptError::Config("dtlz2 needs dim > 2 (dim > number of objectives)".into())),
            Problem::Zdt1 { dim } if dim < 2 => Err(OptError::Config("zdt1 needs dim >= 2".into())),
            _ => Ok(p),
        }
    }

    pub fn name(&self) -> String {
        match self {
            Problem::BraninCurrin => "branin-currin".into(),
            Problem::Dtlz2 { dim } => format!("dtlz2-{dim}d"),
            Problem::Zdt1 { dim } => format!("zdt1-{dim}d"),
        }
    }

    pub fn dim(&self) -> usize {
        match *self {
            Problem::BraninCurrin => 2,
            Problem::Dtlz2 { dim } | Problem::Zdt1 { dim } => dim,
        }
    }

    pub fn objectives(&self) -> usize {
        2
    }

    /// BoTorch's reference points (minimisation).
    pub fn reference_point(&self) -> Vec<f64> {
        match self {
            Problem::BraninCurrin => vec![18.0, 6.0],
            Problem::Dtlz2 { .. } => vec![1.1, 1.1],
            Problem::Zdt1 { .. } => vec![11.0, 11.0],
        }
    }

    /// BoTorch's `_max_hv`.
    pub fn max_hypervolume(&self) -> f64 {
        match self {
            Problem::BraninCurrin => 59.360_118_748_677_46,
            Problem::Dtlz2 { .. } => 1.1 * 1.1 - PI / 4.0,
            Problem::Zdt1 { .. } => 120.0 + 2.0 / 3.0,
        }
    }

    /// Objective values (minimised) at x ∈ [0, 1]^d.
    pub fn evaluate(&self, x: &[f64]) -> Vec<f64> {
        match *self {
            Problem::BraninCurrin => vec![branin(15.0 * x[0] - 5.0, 15.0 * x[1]), currin(x[0], x[1])],
            Problem::Dtlz2 { dim } => {
                let m = 2;
                let k = dim - m + 1;
                let g: f64 = x[dim - k..].iter().map(|v| (v - 0.5).powi(2)).sum();
                (0..m)
                    .map(|i| {
                        let idx = m - 1 - i;
                        let mut f = 1.0 + g;
                        f *= x[..idx].iter().map(|v| (v * PI / 2.0).cos()).product::<f64>();
                        if i > 0 {
                            f *= (x[idx] * PI / 2.0).sin();
                        }
                        f
                    })
                    .collect()
            }
            Problem::Zdt1 { dim } => {
                let f0 = x[0];
                let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (dim - 1) as f64;
                vec![f0, g * (1.0 - (f0 / g).sqrt())]
            }
        }
    }
}

/// Branin on its native domain.
fn branin(x1: f64, x2: f64) -> f64 {
    let t1 = x2 - 5.1 / (4.0 * PI * PI) * x1 * x1 + 5.0 / PI * x1 - 6.0;
    t1 * t1 + 10.0 * (1.0 - 1.0 / (8.0 * PI)) * x1.cos() + 10.0
}

/// Currin exponential; at x2 = 0, exp(−1/0) = 0 as in torch.
fn currin(x0: f64, x1: f64) -> f64 {
    let factor1 = 1.0 - (-1.0 / (2.0 * x1)).exp();
    let numer = 2300.0 * x0.powi(3) + 1900.0 * x0.powi(2) + 2092.0 * x0 + 60.0;
    let denom = 100.0 * x0.powi(3) + 500.0 * x0.powi(2) + 4.0 * x0 + 20.0;
    factor1 * numer / denom
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pareto::hypervolume;

    #[test]
    fn known_values() {
        // Branin's global minimum 0.397887 at (π, 2.275) on its native domain.
        let bc = Problem::BraninCurrin;
        let f = bc.evaluate(&[(PI + 5.0) / 15.0, 2.275 / 15.0]);
        assert!((f[0] - 0.397_887_357_729_738).abs() < 1e-9);
        // Currin at (0.5, 0.5): (1 − e^{−1}) · (287.5 + 475 + 1046 + 60) / (12.5 + 125 + 2 + 20).
        let want = (1.0 - (-1.0f64).exp()) * 1868.5 / 159.5;
        assert!((bc.evaluate(&[0.5, 0.5])[1] - want).abs() < 1e-12);
        // Currin at x1 = 0: the factor is 1: 60 / 20 = 3 at x0 = 0.
        assert_eq!(bc.evaluate(&[0.0, 0.0])[1], 3.0);
        // DTLZ2: with x_m = 0.5 the point lies on the unit circle.
        let d = Problem::Dtlz2 { dim: 4 };
        let f = d.evaluate(&[0.3, 0.5, 0.5, 0.5]);
        assert!((f[0].hypot(f[1]) - 1.0).abs() < 1e-12);
        assert!((f[0] - (0.15 * PI).cos()).abs() < 1e-12);
        // ZDT1 at (0.25, 0, 0, 0): g = 1, f = (0.25, 1 − 0.5).
        assert_eq!(Problem::Zdt1 { dim: 4 }.evaluate(&[0.25, 0.0, 0.0, 0.0]), vec![0.25, 0.5]);
    }

    #[test]
    fn dense_true_fronts_approach_published_max_hypervolumes() {
        // Sample the analytic Pareto sets densely; HV must approach BoTorch's max_hv from below.
        let n = 4000;
        for (p, set) in [
            (Problem::Dtlz2 { dim: 4 }, (0..=n).map(|i| vec![i as f64 / n as f64, 0.5, 0.5, 0.5]).collect::<Vec<_>>()),
            (Problem::Zdt1 { dim: 4 }, (0..=n).map(|i| vec![i as f64 / n as f64, 0.0, 0.0, 0.0]).collect()),
        ] {
            let neg: Vec<Vec<f64>> = set.iter().map(|x| p.evaluate(x).iter().map(|v| -v).collect()).collect();
            let r: Vec<f64> = p.reference_point().iter().map(|v| -v).collect();
            let hv = hypervolume(&neg, &r);
            let max = p.max_hypervolume();
            assert!(hv <= max + 1e-9 && hv > max - 1e-3, "{}: {hv} vs {max}", p.name());
        }
        assert!((Problem::Dtlz2 { dim: 4 }.max_hypervolume() - 0.424_601_836_602_551_7).abs() < 1e-12);
    }
}
