//! Shared helpers of the end-to-end tests.

use furuta_graph::Configs;

/// The shipped configs.
pub fn configs() -> Configs {
    Configs::load(&[]).expect("shipped configs load")
}

/// The discrete LQR of Q = diag(1, 10, 0, 0), R = 8 at the loop rate (θ = −K).
pub fn lqr(configs: &Configs) -> [f64; 4] {
    let ts = 1.0 / configs.plant.sample_rate_hz;
    furuta_analysis::lqr_gains(&configs.plant.model, [1.0, 10.0, 0.0, 0.0], 8.0, true, ts).expect("LQR")
}

pub fn scale(g: [f64; 4], s: f64) -> [f64; 4] {
    g.map(|v| v * s)
}
