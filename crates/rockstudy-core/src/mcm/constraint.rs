//! The constraint maps of the seven configurations: the reduced matrices of each
//! (x = T q + x0, TᵀMT) and the lean of the car on its wheelsets.

use nalgebra::DMatrix;

use crate::config::CONFIGURATIONS;
use crate::error::StudyError;
use crate::params::VehicleParams;
use crate::stick_slip::{SolveCache, MAX_DOF, MAX_ELEMENTS};

use super::forces::friction_rows;
use super::NQ;

/// Reduced matrices of one configuration.
#[derive(Debug, Clone)]
pub(super) struct ConfigData {
    /// Independent coordinates.
    pub(super) n: usize,
    /// Constraint map x = T q + x0 (6 × n, row-major).
    pub(super) t: [[f64; 4]; 6],
    x0: [f64; 6],
    /// q̈ = P f with P = (TᵀMT)⁻¹Tᵀ (n × 6).
    p: [[f64; 6]; 4],
    /// State projection q = Π (x − x0), Π = (TᵀMT)⁻¹TᵀM (n × 6).
    proj: [[f64; 6]; 4],
    /// Multipliers λ = W (Mẍ − f), W = (AAᵀ)⁻¹A (rows: vertical contacts, then lateral).
    pub(super) w: [[f64; 6]; 3],
    pub(super) m: usize,
    /// Reduced mass and stiffness (TᵀMT, TᵀKT of the linear part) for analysis.
    pub(super) mass: DMatrix<f64>,
    /// Stuck-friction solves in this configuration's coordinates.
    pub(super) solves: SolveCache,
    /// Per stuck set, q̈ = P' f + R b folded into one map (built on first use).
    lean: Vec<std::cell::OnceCell<Lean>>,
}

/// The constrained accelerations of one stuck set as one linear map of the generalized
/// forces f and the rail accelerations b of the stuck elements: q̈ = P' f + R b, with
/// P' = (I − R J) P (the right-hand side's hot path).
#[derive(Debug, Clone)]
pub(super) struct Lean {
    pp: [[f64; 6]; NQ],
    rb: [[f64; MAX_ELEMENTS]; NQ],
    /// The stuck multipliers λ = Λf f + Λb b (per element index; 0 for elements not stuck).
    lf: [[f64; 6]; MAX_ELEMENTS],
    lb: [[f64; MAX_ELEMENTS]; MAX_ELEMENTS],
}

impl Lean {
    /// q̈ and λ for forces `f` and rail accelerations `b`.
    #[inline(always)]
    pub(super) fn apply(
        &self,
        f: &[f64; 6],
        b: &[f64; MAX_ELEMENTS],
    ) -> ([f64; NQ], [f64; MAX_ELEMENTS]) {
        let mut qdd = [0.0; NQ];
        for i in 0..NQ {
            let (pp, rb) = (&self.pp[i], &self.rb[i]);
            qdd[i] = pp[0] * f[0]
                + pp[1] * f[1]
                + pp[2] * f[2]
                + pp[3] * f[3]
                + pp[4] * f[4]
                + pp[5] * f[5]
                + rb[0] * b[0]
                + rb[1] * b[1]
                + rb[2] * b[2]
                + rb[3] * b[3];
        }
        let mut lam = [0.0; MAX_ELEMENTS];
        for k in 0..MAX_ELEMENTS {
            let (lf, lb) = (&self.lf[k], &self.lb[k]);
            lam[k] = lf[0] * f[0]
                + lf[1] * f[1]
                + lf[2] * f[2]
                + lf[3] * f[3]
                + lf[4] * f[4]
                + lf[5] * f[5]
                + lb[0] * b[0]
                + lb[1] * b[1]
                + lb[2] * b[2]
                + lb[3] * b[3];
        }
        (qdd, lam)
    }
}

impl ConfigData {
    pub(super) fn build(p: &VehicleParams, index: usize) -> Result<Self, StudyError> {
        let cfg = &CONFIGURATIONS[index];
        let rows = cfg.constraint_rows(p);
        let m = rows.len();
        let n = 6 - m;
        let a = DMatrix::from_fn(m, 6, |i, j| rows[i].0[j]);
        let g0 = nalgebra::DVector::from_fn(m, |i, _| rows[i].1);
        // Independent coordinates: the car body's, plus the bolster roll when n = 4.
        let ind: Vec<usize> = if n == 3 {
            vec![0, 1, 2]
        } else {
            vec![0, 1, 2, 5]
        };
        let dep: Vec<usize> = (0..6).filter(|j| !ind.contains(j)).collect();
        let a_i = DMatrix::from_fn(m, n, |i, j| a[(i, ind[j])]);
        let a_d = DMatrix::from_fn(m, m, |i, j| a[(i, dep[j])]);
        let singular = |what: &str| {
            StudyError::Numerical(format!(
                "configuration {}: {what} is singular for this vehicle (check d, e, b1, b2, c1, c2 \
                 and the masses)",
                cfg.label
            ))
        };
        let a_d_inv = a_d
            .try_inverse()
            .ok_or_else(|| singular("the constraint matrix"))?;
        let t_d = -&a_d_inv * &a_i;
        let x0_d = -&a_d_inv * &g0;
        let mut t = DMatrix::<f64>::zeros(6, n);
        let mut x0 = [0.0; 6];
        for (k, &j) in ind.iter().enumerate() {
            t[(j, k)] = 1.0;
        }
        for (k, &j) in dep.iter().enumerate() {
            for c in 0..n {
                t[(j, c)] = t_d[(k, c)];
            }
            x0[j] = x0_d[k];
        }
        let mdiag = mass_diag(p);
        let mm = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&mdiag));
        let mass = t.transpose() * &mm * &t;
        let mass_inv = mass
            .clone()
            .try_inverse()
            .ok_or_else(|| singular("the reduced mass matrix"))?;
        let pm = &mass_inv * t.transpose();
        let proj = &pm * &mm;
        let aat_inv = (&a * a.transpose())
            .try_inverse()
            .ok_or_else(|| singular("the contact force matrix"))?;
        let w = aat_inv * &a;
        // Friction rows in q: J = a T.
        let rows = friction_rows(p)
            .iter()
            .map(|(a_x, _, _)| {
                let mut r = [0.0; MAX_DOF];
                for c in 0..n {
                    r[c] = (0..6).map(|j| a_x[j] * t[(j, c)]).sum();
                }
                r
            })
            .collect();
        let solves = SolveCache::new(rows, mass_inv.clone());
        let mut out = ConfigData {
            n,
            t: [[0.0; 4]; 6],
            x0,
            p: [[0.0; 6]; 4],
            proj: [[0.0; 6]; 4],
            w: [[0.0; 6]; 3],
            m,
            mass,
            solves,
            lean: (0..1 << MAX_ELEMENTS)
                .map(|_| std::cell::OnceCell::new())
                .collect(),
        };
        for i in 0..6 {
            for j in 0..n {
                out.t[i][j] = t[(i, j)];
            }
        }
        for i in 0..n {
            for j in 0..6 {
                out.p[i][j] = pm[(i, j)];
                out.proj[i][j] = proj[(i, j)];
            }
        }
        for i in 0..m {
            for j in 0..6 {
                out.w[i][j] = w[(i, j)];
            }
        }
        Ok(out)
    }

    /// Full coordinates and velocities from the reduced state y = [q, q̇] (padded to NQ).
    #[inline(always)]
    pub(super) fn expand(&self, y: &[f64]) -> ([f64; 6], [f64; 6]) {
        let Some((q, qd)) = y
            .first_chunk::<NQ>()
            .zip(y.get(NQ..).and_then(|r| r.first_chunk::<NQ>()))
        else {
            return (self.x0, [0.0; 6]);
        };
        let mut x = self.x0;
        let mut xd = [0.0; 6];
        for i in 0..6 {
            let row = &self.t[i];
            x[i] += row[0] * q[0] + row[1] * q[1] + row[2] * q[2] + row[3] * q[3];
            xd[i] = row[0] * qd[0] + row[1] * qd[1] + row[2] * qd[2] + row[3] * qd[3];
        }
        (x, xd)
    }

    /// The folded map of stuck set `mask` (by constraining the columns of P and unit
    /// rail accelerations).
    pub(super) fn lean(&self, mask: u8) -> &Lean {
        self.lean[mask as usize].get_or_init(|| {
            let solve = self.solves.get(mask);
            let mut l = Lean {
                pp: [[0.0; 6]; NQ],
                rb: [[0.0; MAX_ELEMENTS]; NQ],
                lf: [[0.0; 6]; MAX_ELEMENTS],
                lb: [[0.0; MAX_ELEMENTS]; MAX_ELEMENTS],
            };
            for j in 0..6 {
                let mut a = [0.0; NQ];
                for i in 0..self.n {
                    a[i] = self.p[i][j];
                }
                let lam = solve.constrain(&mut a[..self.n], &[0.0; MAX_ELEMENTS]);
                for i in 0..self.n {
                    l.pp[i][j] = a[i];
                }
                for k in 0..MAX_ELEMENTS {
                    l.lf[k][j] = lam[k];
                }
            }
            for e in 0..MAX_ELEMENTS {
                let mut b = [0.0; MAX_ELEMENTS];
                b[e] = 1.0;
                let mut a = [0.0; NQ];
                let lam = solve.constrain(&mut a[..self.n], &b);
                for i in 0..self.n {
                    l.rb[i][e] = a[i];
                }
                for k in 0..MAX_ELEMENTS {
                    l.lb[k][e] = lam[k];
                }
            }
            l
        })
    }

    /// Reduced state from full coordinates (M-weighted projection).
    pub(super) fn reduce(&self, x: &[f64; 6], xd: &[f64; 6]) -> Vec<f64> {
        let mut y = vec![0.0; 2 * NQ];
        for i in 0..self.n {
            for j in 0..6 {
                y[i] += self.proj[i][j] * (x[j] - self.x0[j]);
                y[NQ + i] += self.proj[i][j] * xd[j];
            }
        }
        y
    }
}

pub(super) fn mass_diag(p: &VehicleParams) -> [f64; 6] {
    [p.m_c, p.m_c, p.i_c, p.m_t, p.m_t, p.i_t]
}
