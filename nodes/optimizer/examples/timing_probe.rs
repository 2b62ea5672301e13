//! Timing probe of the fit's building blocks (not part of the deliverable).
use furuta_optimizer::gp::{Gp, GpSpec};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use std::time::Instant;
fn main() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    for &n in &[50usize, 200] {
        let x: Vec<Vec<f64>> = (0..n).map(|_| (0..4).map(|_| rng.random::<f64>()).collect()).collect();
        let y: Vec<Vec<f64>> = x.iter().map(|p| vec![p[0].sin() + p[1], p[2] * p[3]]).collect();
        let spec = GpSpec::new(4, 2, 1);
        let gp = Gp::new(spec.clone(), x, &y, spec.default_params()).unwrap();
        let u = spec.default_params().to_vec();
        let t = Instant::now();
        for _ in 0..10 { gp.log_posterior_grad(&u).unwrap(); }
        println!("n={n} grad eval {:.2} ms", t.elapsed().as_secs_f64() * 100.0);
        let t = Instant::now();
        for _ in 0..10 { gp.log_posterior(gp.params()).unwrap(); }
        println!("n={n} value eval {:.2} ms", t.elapsed().as_secs_f64() * 100.0);
        let a = DMatrix::<f64>::from_fn(n, n, |i, j| (-((i as f64 - j as f64) / 30.0).powi(2)).exp() + if i == j { 0.1 } else { 0.0 });
        let t = Instant::now();
        for _ in 0..10 { let _ = a.clone().symmetric_eigen(); }
        println!("n={n} sym eigen {:.2} ms", t.elapsed().as_secs_f64() * 100.0);
        let b = DMatrix::<f64>::from_fn(2 * n, 2 * n, |i, j| (-((i as f64 - j as f64) / 30.0).powi(2)).exp() + if i == j { 0.1 } else { 0.0 });
        let t = Instant::now();
        for _ in 0..10 { let _ = &b * &b; }
        println!("n={} gemm {:.2} ms", 2 * n, t.elapsed().as_secs_f64() * 100.0);
        let t = Instant::now();
        for _ in 0..10 { let _ = furuta_optimizer::linalg::cholesky_jitter(&b, "x").unwrap(); }
        println!("n={} chol_inv {:.2} ms", 2 * n, t.elapsed().as_secs_f64() * 100.0);
    }
}
