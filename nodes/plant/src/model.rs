//! Rigid-body model of the Qube Servo 2 rotary pendulum in the Quanser workbook form (DESIGN §4).
//!
//! State x = [α, β, α̇, β̇]: α the arm (V > 0 ⇒ α̈ > 0), β the pendulum, 0 = upright.
//! ```text
//! (J0 + c sin²β) α̈ − h cosβ β̈ = τ − Dr α̇ − 2c sinβ cosβ α̇ β̇ − h sinβ β̇² − τ_f
//! −h cosβ α̈ + J2 β̈            = −Dp β̇ + c sinβ cosβ α̇² + gS sinβ
//! τ = kt (V − km α̇) / Rm,   τ_f = F tanh(α̇ / w)   (Coulomb friction, twin profile only)
//! ```

use serde::{Deserialize, Serialize};

use crate::PlantError;

/// Physical parameters of the Qube Servo 2 (SI units; names after the Quanser workbook, lower case).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QubeModel {
    /// Motor armature resistance Rm (Ω).
    pub rm: f64,
    /// Motor torque constant kt (N·m/A).
    pub kt: f64,
    /// Motor back-EMF constant km (V·s/rad).
    pub km: f64,
    /// Arm mass mr (kg).
    pub mr: f64,
    /// Arm length Lr (m): pivot of the pendulum to the motor axis.
    pub lr: f64,
    /// Pendulum mass mp (kg).
    pub mp: f64,
    /// Pendulum length Lp (m).
    pub lp: f64,
    /// Arm inertia about its centre Jr (kg·m²); derived as mr Lr²/12 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jr: Option<f64>,
    /// Pendulum inertia about its centre Jp (kg·m²); derived as mp Lp²/12 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jp: Option<f64>,
    /// Viscous damping of the arm Dr (N·m·s/rad).
    pub dr: f64,
    /// Viscous damping of the pendulum Dp (N·m·s/rad).
    pub dp: f64,
    /// Gravity g (m/s²).
    pub g: f64,
}

impl Default for QubeModel {
    /// The nominal Qube Servo 2 of DESIGN §4 (Quanser courseware values).
    fn default() -> Self {
        QubeModel {
            rm: 8.4,
            kt: 0.042,
            km: 0.042,
            mr: 0.095,
            lr: 0.085,
            mp: 0.024,
            lp: 0.129,
            jr: None,
            jp: None,
            dr: 1.5e-3,
            dp: 5e-4,
            g: 9.81,
        }
    }
}

impl QubeModel {
    /// Arm inertia Jr, given or derived (thin rod about its centre).
    pub fn jr(&self) -> f64 {
        self.jr.unwrap_or(self.mr * self.lr * self.lr / 12.0)
    }

    /// Pendulum inertia Jp, given or derived (thin rod about its centre).
    pub fn jp(&self) -> f64 {
        self.jp.unwrap_or(self.mp * self.lp * self.lp / 12.0)
    }

    /// Rejects parameters that would make the mass matrix singular or the model meaningless.
    pub fn validate(&self) -> Result<(), PlantError> {
        let positive = [
            ("model.rm", self.rm),
            ("model.kt", self.kt),
            ("model.km", self.km),
            ("model.mr", self.mr),
            ("model.lr", self.lr),
            ("model.mp", self.mp),
            ("model.lp", self.lp),
            ("model.g", self.g),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::invalid(field, value, "must be finite and > 0"));
            }
        }
        let non_negative = [("model.jr", self.jr()), ("model.jp", self.jp()), ("model.dr", self.dr), ("model.dp", self.dp)];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::invalid(field, value, "must be finite and >= 0"));
            }
        }
        Ok(())
    }

    /// The workbook coefficients of this model (no added mass, no friction).
    pub fn coefficients(&self) -> Coefficients {
        let (mp, lr, lp) = (self.mp, self.lr, self.lp);
        Coefficients {
            j0: self.jr() + mp * lr * lr,
            j2: self.jp() + mp * lp * lp / 4.0,
            h: mp * lr * lp / 2.0,
            c: mp * lp * lp / 4.0,
            gs: self.g * mp * lp / 2.0,
            dr: self.dr,
            dp: self.dp,
            torque_per_volt: self.kt / self.rm,
            back_emf_damping: self.kt * self.km / self.rm,
            coulomb_torque: 0.0,
            coulomb_width: 0.01,
            lr,
            g: self.g,
        }
    }
}

/// The lumped coefficients the equations of motion use; the plant's hot path works on these only.
///
/// Fields are public so that profiles and analyses can adjust them (twin damping, extra inertia).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// Arm inertia about the motor axis with the pendulum mass at the tip, J0 (kg·m²).
    pub j0: f64,
    /// Pendulum inertia about its pivot, J2 (kg·m²).
    pub j2: f64,
    /// Arm–pendulum coupling h (kg·m²).
    pub h: f64,
    /// Pendulum inertia seen by the arm when tilted, c (kg·m²): adds c sin²β to J0.
    pub c: f64,
    /// Gravity torque coefficient gS (N·m): the pendulum feels gS sinβ.
    pub gs: f64,
    /// Arm viscous damping Dr (N·m·s/rad).
    pub dr: f64,
    /// Pendulum viscous damping Dp (N·m·s/rad).
    pub dp: f64,
    /// kt / Rm (N·m/V).
    pub torque_per_volt: f64,
    /// kt km / Rm (N·m·s/rad): the back-EMF acts as arm damping.
    pub back_emf_damping: f64,
    /// Coulomb friction level F on the arm (N·m); 0 = none.
    pub coulomb_torque: f64,
    /// Velocity width w of the smooth sign tanh(α̇/w) (rad/s).
    pub coulomb_width: f64,
    /// Arm length Lr (m), kept for adding masses at the pendulum.
    pub lr: f64,
    /// Gravity g (m/s²), kept for adding masses at the pendulum.
    pub g: f64,
}

impl Coefficients {
    /// Adds a point mass `mass` (kg) on the pendulum at distance `distance` (m) from its pivot.
    ///
    /// From its kinetic energy: the point sits at Lr e_r − L sinβ e_t + L cosβ e_z (e_r along the arm,
    /// e_t the arm's direction of motion), so its speed² is
    /// (Lr² + L² sin²β) α̇² − 2 Lr L cosβ α̇ β̇ + L² β̇², and its height L cosβ. Matching the terms with
    /// the workbook form gives J0 += m Lr², c += m L², h += m Lr L, J2 += m L², gS += g m L.
    /// DESIGN §4 lists all but the J0 term: the mass rides on the arm tip, so the arm carries m Lr² more.
    pub fn with_point_mass(mut self, mass: f64, distance: f64) -> Self {
        let (m, l) = (mass, distance);
        self.j0 += m * self.lr * self.lr;
        self.j2 += m * l * l;
        self.c += m * l * l;
        self.h += m * self.lr * l;
        self.gs += self.g * m * l;
        self
    }

    /// The mass matrix M(β) of the workbook form, [[J0 + c sin²β, −h cosβ], [−h cosβ, J2]].
    pub fn mass_matrix(&self, beta: f64) -> [[f64; 2]; 2] {
        let (s, co) = beta.sin_cos();
        let m12 = -self.h * co;
        [[self.j0 + self.c * s * s, m12], [m12, self.j2]]
    }

    /// ẋ = f(x, V). The hot path: one `sin_cos`, the 2×2 mass matrix solved in closed form, no
    /// allocation.
    #[inline]
    pub fn derivative(&self, x: &[f64; 4], voltage: f64) -> [f64; 4] {
        let [_, beta, ad, bd] = *x;
        let (s, co) = beta.sin_cos();
        let sc = s * co;
        let m11 = self.j0 + self.c * s * s;
        let m12 = -self.h * co;
        let m22 = self.j2;
        let mut tau = self.torque_per_volt * voltage - (self.back_emf_damping + self.dr) * ad;
        if self.coulomb_torque != 0.0 {
            tau -= self.coulomb_torque * (ad / self.coulomb_width).tanh();
        }
        let f1 = tau - 2.0 * self.c * sc * ad * bd - self.h * s * bd * bd;
        let f2 = -self.dp * bd + self.c * sc * ad * ad + self.gs * s;
        let inv_det = 1.0 / (m11 * m22 - m12 * m12);
        let acc_arm = (m22 * f1 - m12 * f2) * inv_det;
        let acc_pend = (m11 * f2 - m12 * f1) * inv_det;
        [ad, bd, acc_arm, acc_pend]
    }

    /// One classical RK4 step of length `dt` with the voltage held constant.
    ///
    /// (Rotating the first stage's sin/cos to the later stages instead of calling `sin_cos` four times
    /// was measured: 5 % faster, not worth the code. The step is bound by the dependency chain.)
    #[inline]
    pub fn rk4_step(&self, x: &[f64; 4], voltage: f64, dt: f64) -> [f64; 4] {
        let k1 = self.derivative(x, voltage);
        let k2 = self.derivative(&axpy(x, 0.5 * dt, &k1), voltage);
        let k3 = self.derivative(&axpy(x, 0.5 * dt, &k2), voltage);
        let k4 = self.derivative(&axpy(x, dt, &k3), voltage);
        let mut out = *x;
        for i in 0..4 {
            out[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        out
    }
}

/// x + a·y.
#[inline]
fn axpy(x: &[f64; 4], a: f64, y: &[f64; 4]) -> [f64; 4] {
    [x[0] + a * y[0], x[1] + a * y[1], x[2] + a * y[2], x[3] + a * y[3]]
}

/// ẋ = f(x, V) of the model as configured (no added mass, no friction); for linearisation checks.
pub fn derivative(model: &QubeModel, x: &[f64; 4], voltage: f64) -> [f64; 4] {
    model.coefficients().derivative(x, voltage)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Position of a point on the pendulum at distance `l` from its pivot, in a frame fixed to the base.
    /// β > 0 tilts the pendulum against the arm's direction of motion (it lags when the arm accelerates).
    pub(crate) fn point_position(lr: f64, l: f64, alpha: f64, beta: f64) -> [f64; 3] {
        let (sa, ca) = alpha.sin_cos();
        let er = [ca, sa, 0.0];
        let et = [-sa, ca, 0.0];
        let (sb, cb) = beta.sin_cos();
        [lr * er[0] - l * sb * et[0], lr * er[1] - l * sb * et[1], l * cb]
    }

    /// Speed² of that point, by a central difference of its position along (α̇, β̇): independent of
    /// the workbook algebra.
    fn point_speed2(lr: f64, l: f64, x: &[f64; 4]) -> f64 {
        let eps = 1e-6;
        let p = point_position(lr, l, x[0] + eps * x[2], x[1] + eps * x[3]);
        let q = point_position(lr, l, x[0] - eps * x[2], x[1] - eps * x[3]);
        (0..3).map(|i| ((p[i] - q[i]) / (2.0 * eps)).powi(2)).sum()
    }

    /// Total energy of the workbook model's body: the arm (Jr), the pendulum as its mass at Lp/2 plus
    /// Jp about the pivot axis (the Quanser simplification), optional point masses; from Cartesian
    /// kinematics, not from the coefficients.
    pub(crate) fn cartesian_energy(model: &QubeModel, masses: &[(f64, f64)], x: &[f64; 4]) -> f64 {
        let mut e = 0.5 * model.jr() * x[2] * x[2] + 0.5 * model.jp() * x[3] * x[3];
        let mut bodies = vec![(model.mp, model.lp / 2.0)];
        bodies.extend_from_slice(masses);
        for (m, l) in bodies {
            e += 0.5 * m * point_speed2(model.lr, l, x);
            e += m * model.g * point_position(model.lr, l, x[0], x[1])[2];
        }
        e
    }

    #[test]
    fn point_mass_coefficients_match_its_kinetic_and_potential_energy() {
        let model = QubeModel::default();
        let (m, l) = (0.010, model.lp + 0.08);
        let base = model.coefficients();
        let with = base.with_point_mass(m, l);
        for &beta in &[0.0, 0.3, -1.1, 2.5] {
            // The added kinetic energy is ½ q̇ᵀ ΔM q̇: recover ΔM by polarisation of the point's speed².
            let t = |ad: f64, bd: f64| 0.5 * m * point_speed2(model.lr, l, &[0.4, beta, ad, bd]);
            let dm11 = 2.0 * t(1.0, 0.0);
            let dm22 = 2.0 * t(0.0, 1.0);
            let dm12 = t(1.0, 1.0) - t(1.0, 0.0) - t(0.0, 1.0);
            let (mb, mw) = (base.mass_matrix(beta), with.mass_matrix(beta));
            let tol = 1e-9;
            assert!((mw[0][0] - mb[0][0] - dm11).abs() < tol, "M11 at β={beta}");
            assert!((mw[0][1] - mb[0][1] - dm12).abs() < tol, "M12 at β={beta}");
            assert!((mw[1][1] - mb[1][1] - dm22).abs() < tol, "M22 at β={beta}");
            // Generalised gravity force on β is −∂V/∂β; the model's is ΔgS sinβ.
            let v = |b: f64| m * model.g * point_position(model.lr, l, 0.4, b)[2];
            let force = -(v(beta + 1e-6) - v(beta - 1e-6)) / 2e-6;
            assert!(((with.gs - base.gs) * beta.sin() - force).abs() < 1e-8, "gS at β={beta}");
        }
        // The J0 term DESIGN §4 leaves out is really there.
        assert!((with.j0 - base.j0 - m * model.lr * model.lr).abs() < 1e-15);
    }

    #[test]
    fn nominal_coefficients_match_the_cartesian_body() {
        // Same polarisation check for the unmodified workbook coefficients against the body of
        // `cartesian_energy` (arm Jr, pendulum mass at Lp/2 and Jp about the pivot axis).
        let model = QubeModel::default();
        let c = model.coefficients();
        for &beta in &[0.0, 0.7, -2.0] {
            let t = |ad, bd| cartesian_energy(&model, &[], &[0.0, beta, ad, bd]) - cartesian_energy(&model, &[], &[0.0, beta, 0.0, 0.0]);
            let m = c.mass_matrix(beta);
            assert!((2.0 * t(1.0, 0.0) - m[0][0]).abs() < 1e-10);
            assert!((2.0 * t(0.0, 1.0) - m[1][1]).abs() < 1e-10);
            assert!((t(1.0, 1.0) - t(1.0, 0.0) - t(0.0, 1.0) - m[0][1]).abs() < 1e-10);
        }
    }

    #[test]
    fn open_loop_poles_about_upright() {
        // Eigenvalues of a central-difference Jacobian (independent of any hand linearisation).
        let model = QubeModel::default();
        let mut a = nalgebra::Matrix4::<f64>::zeros();
        for j in 0..4 {
            let eps = 1e-6;
            let mut xp = [0.0; 4];
            let mut xm = [0.0; 4];
            xp[j] = eps;
            xm[j] = -eps;
            let (fp, fm) = (derivative(&model, &xp, 0.0), derivative(&model, &xm, 0.0));
            for i in 0..4 {
                a[(i, j)] = (fp[i] - fm[i]) / (2.0 * eps);
            }
        }
        let mut poles: Vec<f64> = a
            .complex_eigenvalues()
            .iter()
            .map(|z| {
                assert!(z.im.abs() < 1e-9, "pole {z} should be real");
                z.re
            })
            .collect();
        poles.sort_by(f64::total_cmp);
        let expected = [-30.05, -6.12, 0.0, 10.55];
        for (p, e) in poles.iter().zip(expected) {
            assert!((p - e).abs() < 0.05, "poles {poles:?}, expected {expected:?}");
        }
    }

    #[test]
    fn voltage_accelerates_the_arm_positively() {
        let a = derivative(&QubeModel::default(), &[0.0; 4], 1.0);
        assert!(a[2] > 0.0);
    }

    /// A swinging trajectory with large angles and velocities, used by the integrator tests.
    fn swing() -> [f64; 4] {
        [0.2, 2.0, 3.0, -5.0]
    }

    #[test]
    fn rk4_is_fourth_order() {
        let c = QubeModel::default().coefficients();
        let run = |n: usize| {
            let dt = 0.2 / n as f64;
            let mut x = swing();
            for _ in 0..n {
                x = c.rk4_step(&x, 2.0, dt);
            }
            x
        };
        let reference = run(20_000);
        let err = |n| {
            let x = run(n);
            (0..4).map(|i| (x[i] - reference[i]).abs()).fold(0.0, f64::max)
        };
        // Halving the step must divide the error by 2⁴ = 16.
        for n in [50, 100] {
            let ratio = err(n) / err(2 * n);
            assert!((13.0..19.0).contains(&ratio), "error ratio {ratio} at n = {n}");
        }
    }

    #[test]
    fn frictionless_unpowered_pendulum_conserves_energy() {
        // kt ≈ 0 removes the back-EMF damping, which acts even at 0 V.
        let model = QubeModel { dr: 0.0, dp: 0.0, kt: 1e-300, ..QubeModel::default() };
        let masses = [(0.005, model.lp)];
        let c = model.coefficients().with_point_mass(masses[0].0, masses[0].1);
        let mut x = swing();
        let e0 = cartesian_energy(&model, &masses, &x);
        let mut worst: f64 = 0.0;
        for _ in 0..2500 {
            for _ in 0..4 {
                x = c.rk4_step(&x, 0.0, 0.002 / 4.0);
            }
            worst = worst.max((cartesian_energy(&model, &masses, &x) - e0).abs());
        }
        // Energy scale: the pendulum's potential swing 2 gS ≈ 0.03 J; allow 1e-7 of it.
        let scale = 2.0 * c.gs;
        assert!(worst < 1e-7 * scale, "energy drift {worst} J");
        // And it really swung: energy is exchanged between potential and kinetic.
        assert!(x[1].abs() > 0.1);
    }
}
