//! What the simulation layer needs from a vehicle model, and the quantities it samples.

use crate::integrate::HybridSystem;

/// Quantities of interest at one instant, common to the MCM and the SCM.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Car body roll θ_c [rad], lateral Y_c [in], vertical Z_c [in] (from static equilibrium).
    pub theta_c: f64,
    pub y_c: f64,
    pub z_c: f64,
    /// Bolster roll θ_t [rad].
    pub theta_t: f64,
    /// Configuration index into `config::CONFIGURATIONS` (7 = car airborne, SCM only).
    pub config: usize,
    /// Car body – bolster forces [lbf]: L1 right / L2 left centre plate edge, L3 right /
    /// L4 left side bearing (compression positive), L5 lateral.
    pub l: [f64; 5],
    /// Vertical wheel loads R_R, R_L [lbf] (compression positive; 0 when lifted).
    pub r_r: f64,
    pub r_l: f64,
    /// Bolster on the gib stop.
    pub gib_contact: bool,
    /// Cross level input Z_cr = (Z_R − Z_L)/2 [in].
    pub cross_level: f64,
}

/// A vehicle model that the simulation layer can run.
pub trait VehicleModel: HybridSystem {
    /// State at t = 0 consistent with the track: static equilibrium on the rails as they are
    /// at t = 0, moving with them (docs/MODEL.md §6).
    fn initial_state(&self) -> Vec<f64>;
    /// Static equilibrium on level track, at rest (ignores the rail input at t = 0).
    fn level_state(&self) -> Vec<f64>;
    /// State at t = 0 with all springs unstrained and zero velocity (the seed's App. II start).
    fn unloaded_state(&self) -> Vec<f64>;
    /// Sampled outputs at (t, y).
    fn sample(&self, t: f64, y: &[f64]) -> Sample;
    /// Static vertical load of one wheel [lbf].
    fn static_wheel_load(&self) -> f64;
}

/// Regularized Coulomb sign: sat(v / width).
#[inline]
pub fn friction_sign(v: f64, width: f64) -> f64 {
    (v / width).clamp(-1.0, 1.0)
}

/// Newton's method with a finite-difference Jacobian for small static problems
/// `residual(q) = 0`; returns the root or the best iterate after `max_iter`.
pub fn newton(
    q0: &[f64],
    mut residual: impl FnMut(&[f64]) -> Vec<f64>,
    tol: f64,
    max_iter: usize,
) -> Vec<f64> {
    let n = q0.len();
    let mut q = q0.to_vec();
    for _ in 0..max_iter {
        let r = residual(&q);
        let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < tol {
            break;
        }
        let mut jac = nalgebra::DMatrix::<f64>::zeros(n, n);
        for j in 0..n {
            let h = 1e-6 * q[j].abs().max(1e-3);
            let mut qp = q.clone();
            qp[j] += h;
            let rp = residual(&qp);
            for i in 0..n {
                jac[(i, j)] = (rp[i] - r[i]) / h;
            }
        }
        let rhs = nalgebra::DVector::from_vec(r.iter().map(|v| -v).collect());
        match jac.lu().solve(&rhs) {
            Some(dq) => {
                for j in 0..n {
                    q[j] += dq[j];
                }
            }
            None => break,
        }
    }
    q
}
