//! Projected L-BFGS for box-constrained minimisation (a small L-BFGS-B): two-loop
//! recursion on the free variables, projection onto the box, Armijo backtracking along
//! the projected path. Used for the MAP fit (log space) and acquisition refinement.

#[derive(Clone, Debug)]
pub struct LbfgsOptions {
    pub max_iters: usize,
    pub memory: usize,
    /// Stop when the projected gradient's max-norm falls below this.
    pub gtol: f64,
    /// Stop when the relative decrease of f in one step falls below this.
    pub ftol: f64,
}

impl Default for LbfgsOptions {
    fn default() -> Self {
        Self { max_iters: 100, memory: 8, gtol: 1e-6, ftol: 1e-10 }
    }
}

#[derive(Clone, Debug)]
pub struct LbfgsResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub iters: usize,
    pub evals: usize,
}

fn project(x: &mut [f64], lo: &[f64], hi: &[f64]) {
    for i in 0..x.len() {
        x[i] = x[i].clamp(lo[i], hi[i]);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimise `fg` (value and gradient; None = cannot evaluate there, treated as +∞) over
/// the box [lo, hi] from `x0`. Returns None only if `fg` fails at the (projected) start.
pub fn minimize_box<F>(mut fg: F, x0: &[f64], lo: &[f64], hi: &[f64], opts: &LbfgsOptions) -> Option<LbfgsResult>
where
    F: FnMut(&[f64]) -> Option<(f64, Vec<f64>)>,
{
    let n = x0.len();
    let mut x = x0.to_vec();
    project(&mut x, lo, hi);
    let (mut f, mut g) = fg(&x).filter(|(f, g)| f.is_finite() && g.iter().all(|v| v.is_finite()))?;
    let mut evals = 1;
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let mut iters = 0;
    // Variables at a bound with the gradient pushing outwards are held fixed this step.
    let free = |x: &[f64], g: &[f64], i: usize| !((x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0));
    while iters < opts.max_iters {
        iters += 1;
        let pg_norm = (0..n).filter(|&i| free(&x, &g, i)).map(|i| g[i].abs()).fold(0.0, f64::max);
        if pg_norm < opts.gtol {
            break;
        }
        // Two-loop recursion on the free subspace.
        let mask: Vec<bool> = (0..n).map(|i| free(&x, &g, i)).collect();
        let mut q: Vec<f64> = (0..n).map(|i| if mask[i] { g[i] } else { 0.0 }).collect();
        let k = s_hist.len();
        let mut alpha = vec![0.0; k];
        for j in (0..k).rev() {
            let rho = 1.0 / dot(&y_hist[j], &s_hist[j]);
            alpha[j] = rho * dot(&s_hist[j], &q);
            for i in 0..n {
                q[i] -= alpha[j] * y_hist[j][i];
            }
        }
        let gamma = if k > 0 { dot(&s_hist[k - 1], &y_hist[k - 1]) / dot(&y_hist[k - 1], &y_hist[k - 1]) } else { 1.0 };
        for v in q.iter_mut() {
            *v *= gamma;
        }
        for j in 0..k {
            let rho = 1.0 / dot(&y_hist[j], &s_hist[j]);
            let beta = rho * dot(&y_hist[j], &q);
            for i in 0..n {
                q[i] += s_hist[j][i] * (alpha[j] - beta);
            }
        }
        let mut d: Vec<f64> = (0..n).map(|i| if mask[i] { -q[i] } else { 0.0 }).collect();
        if dot(&d, &g) >= 0.0 {
            // Not a descent direction (curvature info stale): steepest descent, fresh memory.
            d = (0..n).map(|i| if mask[i] { -g[i] } else { 0.0 }).collect();
            s_hist.clear();
            y_hist.clear();
        }
        let mut t = if s_hist.is_empty() { (1.0 / d.iter().map(|v| v.abs()).fold(0.0, f64::max)).min(1.0) } else { 1.0 };
        let mut accepted = None;
        for _ in 0..40 {
            let mut xn: Vec<f64> = (0..n).map(|i| x[i] + t * d[i]).collect();
            project(&mut xn, lo, hi);
            let step: Vec<f64> = (0..n).map(|i| xn[i] - x[i]).collect();
            let dec = dot(&g, &step);
            if step.iter().all(|v| *v == 0.0) {
                break;
            }
            evals += 1;
            if let Some((fnew, gnew)) = fg(&xn)
                && fnew.is_finite()
                && gnew.iter().all(|v| v.is_finite())
                && fnew <= f + 1e-4 * dec
            {
                accepted = Some((xn, fnew, gnew, step));
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fnew, gnew, step)) = accepted else { break };
        let yv: Vec<f64> = (0..n).map(|i| gnew[i] - g[i]).collect();
        let sy = dot(&step, &yv);
        if sy > 1e-12 * dot(&yv, &yv).max(1e-300) {
            s_hist.push(step);
            y_hist.push(yv);
            if s_hist.len() > opts.memory {
                s_hist.remove(0);
                y_hist.remove(0);
            }
        }
        let rel = (f - fnew).abs() / f.abs().max(fnew.abs()).max(1.0);
        x = xn;
        f = fnew;
        g = gnew;
        if rel < opts.ftol {
            break;
        }
    }
    Some(LbfgsResult { x, f, iters, evals })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rosen(x: &[f64]) -> Option<(f64, Vec<f64>)> {
        let (a, b) = (x[0], x[1]);
        let f = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
        let g = vec![-2.0 * (1.0 - a) - 400.0 * a * (b - a * a), 200.0 * (b - a * a)];
        Some((f, g))
    }

    #[test]
    fn finds_rosenbrock_minimum() {
        let o = LbfgsOptions { max_iters: 500, ..Default::default() };
        let r = minimize_box(rosen, &[-1.2, 1.0], &[-5.0, -5.0], &[5.0, 5.0], &o).unwrap();
        assert!((r.x[0] - 1.0).abs() < 1e-4 && (r.x[1] - 1.0).abs() < 1e-4, "{:?}", r.x);
    }

    #[test]
    fn respects_active_bound() {
        // min (x-2)² + (y+1)² on [0,1]²: the solution (1, 0) lies on two bounds.
        let fg = |x: &[f64]| Some(((x[0] - 2.0).powi(2) + (x[1] + 1.0).powi(2), vec![2.0 * (x[0] - 2.0), 2.0 * (x[1] + 1.0)]));
        let r = minimize_box(fg, &[0.3, 0.7], &[0.0, 0.0], &[1.0, 1.0], &LbfgsOptions::default()).unwrap();
        assert_eq!(r.x, vec![1.0, 0.0]);
        // Bounded Rosenbrock with the optimum cut off: on [-2, 0.5] x [-2, 2] the minimiser
        // is a = 0.5, b = 0.25 (b = a² there, and ∂f/∂a < 0 pushes a to the bound).
        let o = LbfgsOptions { max_iters: 500, ..Default::default() };
        let r = minimize_box(rosen, &[-1.0, 1.0], &[-2.0, -2.0], &[0.5, 2.0], &o).unwrap();
        assert!((r.x[0] - 0.5).abs() < 1e-8 && (r.x[1] - 0.25).abs() < 1e-5, "{:?}", r.x);
    }
}
