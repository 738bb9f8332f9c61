//! Reduced matrices for linear checks and the static equilibrium states of the model.

use nalgebra::DMatrix;

use crate::model::newton;
use crate::stick_slip::Phases;

use super::forces::Rails;
use super::{padded, Mcm, NQ};

impl Mcm {
    /// Reduced mass matrix TᵀMT of configuration `index`.
    pub fn reduced_mass(&self, index: usize) -> DMatrix<f64> {
        self.cfg[index].mass.clone()
    }

    /// Reduced stiffness of configuration `index` about static equilibrium (contacts held,
    /// friction off), by differentiating the reduced forces.
    pub fn reduced_stiffness(&self, index: usize) -> DMatrix<f64> {
        let q0 = self.static_q(index, &Rails::default());
        self.reduced_stiffness_at(index, &q0, &Rails::default())
    }

    fn reduced_stiffness_at(&self, index: usize, q0: &[f64], rails: &Rails) -> DMatrix<f64> {
        let c = &self.cfg[index];
        let n = c.n;
        let f0 = self.reduced_static_forces(index, q0, rails);
        DMatrix::from_fn(n, n, |i, j| {
            let h = 1e-6;
            let mut q = q0.to_vec();
            q[j] += h;
            -(self.reduced_static_forces(index, &q, rails)[i] - f0[i]) / h
        })
    }

    /// Reduced generalized forces Tᵀf at rest (velocities zero, friction carrying nothing).
    fn reduced_static_forces(&self, index: usize, q: &[f64], rails: &Rails) -> Vec<f64> {
        let c = &self.cfg[index];
        let y = padded(q);
        let (x, _) = c.expand(&y);
        let (f, _) = self.forces_with(&x, &[0.0; 6], rails, &Phases::all_stuck(self.phases.n));
        (0..c.n)
            .map(|i| (0..6).map(|j| c.t[j][i] * f[j]).sum())
            .collect()
    }
}

impl Mcm {
    /// Static equilibrium in configuration `index` on rails at rest in position `rails`.
    pub(super) fn static_q(&self, index: usize, rails: &Rails) -> Vec<f64> {
        let n = self.cfg[index].n;
        newton(
            &vec![0.0; n],
            |q| {
                self.reduced_static_forces(index, q, rails)
                    .iter()
                    .map(|v| v / 1e4)
                    .collect()
            },
            1e-12,
            20,
        )
    }

    /// The state consistent with the track at `t` in the current configuration: static
    /// equilibrium on the rails as they are at `t`, moving with them (q̇ from the
    /// equilibrium's sensitivity to the rails: K_q q̇ = ∂(Tᵀf)/∂u · u̇).
    pub fn track_equilibrium(&self, t: f64) -> Vec<f64> {
        let s = self.input.at(t);
        let rails = Rails::at_rest(&s);
        let q = self.static_q(self.mode, &rails);
        let eps = 1e-6;
        let mut moved = rails;
        moved.z_r += eps * s.dz_r;
        moved.z_l += eps * s.dz_l;
        moved.ya += eps * s.y().1;
        let f0 = self.reduced_static_forces(self.mode, &q, &rails);
        let f1 = self.reduced_static_forces(self.mode, &q, &moved);
        let k = self.reduced_stiffness_at(self.mode, &q, &rails);
        let n = q.len();
        let rhs = nalgebra::DVector::from_iterator(n, (0..n).map(|i| (f1[i] - f0[i]) / eps));
        let mut y = padded(&q);
        if let Some(qd) = k.lu().solve(&rhs) {
            for i in 0..n {
                y[NQ + i] = qd[i];
            }
        }
        y
    }
}

impl Mcm {
    pub(super) fn static_z_c(&self) -> f64 {
        -(self.p.m_c + self.p.m_t) * self.p.g / (2.0 * self.p.k)
    }
}
