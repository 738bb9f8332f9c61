//! The fixed-point map σ ↦ g(σ) of Fig. 7.1 at fixed element σ's: the mean response
//! (App. VII) by a Newton solve with the expected element forces, the equivalent
//! system, and its stationary covariance (Lyapunov, eq. 7.56, refined to an accurately
//! evaluated residual).

use nalgebra::{DMatrix, DVector};

use crate::lyapunov::solve_continuous_lyapunov;
use crate::scm::{Channel, Element};

use super::equivalent::{equivalent, is_rate, Equivalent};
use super::StochasticError;

/// Map of an input channel onto the filter outputs u = [Z_cr, Z_v, Z_A] (eq. 3.13):
/// Z_R = Z_v + Z_cr, Z_L = Z_v − Z_cr, Y_R = Y_L = Z_A.
fn channel_row(c: Channel) -> [f64; 3] {
    match c {
        Channel::None => [0.0; 3],
        Channel::ZR => [1.0, 1.0, 0.0],
        Channel::ZL => [-1.0, 1.0, 0.0],
        Channel::YR | Channel::YL => [0.0, 0.0, 1.0],
    }
}

/// Output rows over the 27-state vector: deflection and rate of element `e`.
pub(super) fn element_rows(
    e: &Element,
    c_f: &DMatrix<f64>,
    a_f: &DMatrix<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let a = e.row.dense();
    let cr = channel_row(e.input);
    let mut d = DVector::zeros(27);
    let mut v = DVector::zeros(27);
    for i in 0..9 {
        d[i] = a[i];
        v[9 + i] = a[i];
    }
    // −s · c_k · C_F ψ, and for the rate −s · c_k · C_F A_F ψ (C_F B_F = 0: no noise feedthrough).
    let cf_a = c_f * a_f;
    for j in 0..9 {
        let mut sd = 0.0;
        let mut sv = 0.0;
        for (ch, coef) in cr.iter().enumerate() {
            sd += coef * c_f[(ch, j)];
            sv += coef * cf_a[(ch, j)];
        }
        d[18 + j] = -e.input_sign * sd;
        v[18 + j] = -e.input_sign * sv;
    }
    (d, v)
}

/// What the iteration holds fixed: the elements, their output rows, the mass, gravity and
/// the shaping filter.
pub(super) struct Setup {
    pub(super) elements: Vec<Element>,
    /// Deflection and rate rows over the 27 states (eq. 7.24 with the filter outputs).
    pub(super) rows: Vec<(DVector<f64>, DVector<f64>)>,
    /// Dense deflection rows over the 9 coordinates.
    pub(super) dense: Vec<[f64; 9]>,
    pub(super) mass: [f64; 9],
    pub(super) gravity: [f64; 9],
    pub(super) filter: crate::track_psd::StackedFilter,
    pub(super) b0: DMatrix<f64>,
    pub(super) q: DMatrix<f64>,
    pub(super) width: f64,
}

/// One evaluation of the fixed-point map σ ↦ g(σ) (Fig. 7.1): the mean at σ, the
/// equivalent system, its covariance and the σ's it implies.
pub(super) struct Eval {
    pub(super) mean: [f64; 9],
    pub(super) eqs: Vec<Equivalent>,
    pub(super) a0: DMatrix<f64>,
    pub(super) p: DMatrix<f64>,
    pub(super) g: Vec<f64>,
}

/// Why one evaluation of the fixed-point map failed.
pub(super) enum EvalFailure {
    /// The equivalent system has no stationary response (or its Lyapunov solve failed).
    System(StochasticError),
    /// The mean equation (App. VII) has no solution the Newton iteration could find.
    Mean(f64),
}

impl EvalFailure {
    pub(super) fn describe(&self) -> String {
        match self {
            EvalFailure::System(e) => e.to_string(),
            EvalFailure::Mean(r) => {
                format!("the mean response (App. VII) did not converge (relative residual {r:e})")
            }
        }
    }
}

impl Setup {
    pub(super) fn mu(&self, k: usize, mean: &[f64; 9]) -> f64 {
        (0..9).map(|i| self.dense[k][i] * mean[i]).sum()
    }

    /// Residual Σ a E[F] + gravity of the mean equation (App. VII) and K_eq = Σ η a aᵀ (the
    /// residual's Jacobian is −K_eq).
    fn mean_residual(&self, sigma: &[f64], mean: &[f64; 9]) -> (DVector<f64>, DMatrix<f64>) {
        let mut resid = DVector::from_row_slice(&self.gravity);
        let mut k_eq = DMatrix::<f64>::zeros(9, 9);
        for (k, e) in self.elements.iter().enumerate() {
            if is_rate(e.law) {
                continue;
            }
            let eq = equivalent(e.law, self.mu(k, mean), sigma[k], sigma[k], self.width);
            let a = &self.dense[k];
            for i in 0..9 {
                resid[i] += a[i] * eq.mean_force;
                for j in 0..9 {
                    k_eq[(i, j)] += eq.coefficient * a[i] * a[j];
                }
            }
        }
        (resid, k_eq)
    }

    /// Newton on the mean equation from `start`, with a backtracking line search on the
    /// residual norm and, where K_eq is singular, the Levenberg–Marquardt step
    /// (K_eq + λ diag)⁻¹. Returns the mean and its residual relative to the weight.
    fn mean(&self, sigma: &[f64], start: [f64; 9]) -> ([f64; 9], f64) {
        let scale = DVector::from_row_slice(&self.gravity).norm().max(1e-300);
        let mut m = start;
        let (mut r, mut k) = self.mean_residual(sigma, &m);
        let mut rn = r.norm();
        for _ in 0..60 {
            if rn <= 1e-13 * scale {
                break;
            }
            let Some(dm) = regularized_solve(&k, &r) else {
                break;
            };
            // Armijo backtracking: the Newton direction descends ‖R‖² (dR/dα = −R).
            let mut alpha = 1.0;
            let mut accepted = None;
            while alpha >= 1.0 / 1024.0 {
                let mut trial = m;
                for i in 0..9 {
                    trial[i] += alpha * dm[i];
                }
                let (rt, kt) = self.mean_residual(sigma, &trial);
                let rtn = rt.norm();
                if rtn.is_finite() && rtn <= (1.0 - 1e-4 * alpha) * rn {
                    accepted = Some((trial, rt, kt, rtn));
                    break;
                }
                alpha *= 0.5;
            }
            let Some((trial, rt, kt, rtn)) = accepted else {
                break;
            };
            m = trial;
            r = rt;
            k = kt;
            rn = rtn;
        }
        (m, rn / scale)
    }

    /// The fixed-point map at σ: mean (warm-started at `mean0`), equivalents, A0 (eq. 7.49),
    /// covariance (eq. 7.56) and the element σ's of that covariance.
    pub(super) fn evaluate(&self, sigma: &[f64], mean0: [f64; 9]) -> Result<Eval, EvalFailure> {
        let (mean, mean_res) = self.mean(sigma, mean0);
        if !(mean_res <= 1e-8) {
            return Err(EvalFailure::Mean(mean_res));
        }
        let eqs: Vec<Equivalent> = self
            .elements
            .iter()
            .enumerate()
            .map(|(k, e)| equivalent(e.law, self.mu(k, &mean), sigma[k], sigma[k], self.width))
            .collect();
        // The 27-state system (eqs. 7.43–7.49).
        let mut k_eq = DMatrix::<f64>::zeros(9, 9);
        let mut c_eq = DMatrix::<f64>::zeros(9, 9);
        let mut b_u = DMatrix::<f64>::zeros(9, 3);
        for (k, e) in self.elements.iter().enumerate() {
            let a = &self.dense[k];
            let coef = eqs[k].coefficient;
            let target = if is_rate(e.law) { &mut c_eq } else { &mut k_eq };
            for i in 0..9 {
                for j in 0..9 {
                    target[(i, j)] += coef * a[i] * a[j];
                }
            }
            if !is_rate(e.law) && e.input != Channel::None {
                let cr = channel_row(e.input);
                for i in 0..9 {
                    for ch in 0..3 {
                        b_u[(i, ch)] += coef * e.input_sign * a[i] * cr[ch];
                    }
                }
            }
        }
        let mut a0 = DMatrix::<f64>::zeros(27, 27);
        let bu_cf = &b_u * &self.filter.c_f;
        for i in 0..9 {
            a0[(i, 9 + i)] = 1.0;
            for j in 0..9 {
                a0[(9 + i, j)] = -k_eq[(i, j)] / self.mass[i];
                a0[(9 + i, 9 + j)] = -c_eq[(i, j)] / self.mass[i];
                a0[(9 + i, 18 + j)] = bu_cf[(i, j)] / self.mass[i];
                a0[(18 + i, 18 + j)] = self.filter.a_f[(i, j)];
            }
        }
        // Covariance, eq. 7.56 (the solver checks the stability of A0), with one step of
        // iterative refinement: relative deflections such as the stabilizer's (car body
        // against side frame, which move almost together) cancel in aᵀPa and amplify the
        // solver's ~1e-7 residual to ~1e-5 in σ, a noise floor above the tolerance.
        let p =
            solve_continuous_lyapunov(&a0, &self.q).map_err(|e| EvalFailure::System(e.into()))?;
        let p = refine_once(&a0, p, &self.q);
        let g = (0..self.elements.len())
            .map(|k| {
                let r = if is_rate(self.elements[k].law) {
                    &self.rows[k].1
                } else {
                    &self.rows[k].0
                };
                (r.transpose() * &p * r)[(0, 0)].max(0.0).sqrt()
            })
            .collect();
        Ok(Eval {
            mean,
            eqs,
            a0,
            p,
            g,
        })
    }

    /// Fixed-point residual max_k |g_k − σ_k| / (g_k + floor), the floor being 1e-3 of the
    /// largest σ of the same kind (deflection or rate): tiny σ's of elements that hardly
    /// move carry Lyapunov round-off, not information.
    pub(super) fn residual(&self, sigma: &[f64], g: &[f64]) -> f64 {
        let floor = |rate: bool| {
            let m = self
                .elements
                .iter()
                .zip(g)
                .filter(|(e, _)| is_rate(e.law) == rate)
                .fold(0.0f64, |m, (_, s)| m.max(*s));
            (1e-3 * m).max(1e-12)
        };
        let (floor_d, floor_v) = (floor(false), floor(true));
        (0..sigma.len())
            .map(|k| {
                let fl = if is_rate(self.elements[k].law) {
                    floor_v
                } else {
                    floor_d
                };
                (g[k] - sigma[k]).abs() / (g[k] + fl)
            })
            .fold(
                0.0f64,
                |m, v| if v.is_nan() { f64::INFINITY } else { m.max(v) },
            )
    }
}

/// One step of iterative refinement of a Lyapunov solution P (kept when it lowers the
/// accurately evaluated residual).
fn refine_once(a0: &DMatrix<f64>, p: DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let r = accurate_residual(a0, &p, q);
    let r_sym = (&r + r.transpose()) * 0.5;
    let Ok(dp) = crate::lyapunov::bartels_stewart(a0, &r_sym) else {
        return p;
    };
    let candidate = &p + dp;
    if accurate_residual(a0, &candidate, q).norm() < r.norm() {
        candidate
    } else {
        p
    }
}

/// Solve K x = r; where K is numerically singular, (K + λ D) x = r with D = diag(K) (or
/// the identity where a diagonal is 0) and λ raised from 1e-10 by decades.
fn regularized_solve(k: &DMatrix<f64>, r: &DVector<f64>) -> Option<DVector<f64>> {
    let ok = |x: &DVector<f64>| x.iter().all(|v| v.is_finite());
    let kmax = k.diagonal().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Reject pivots below ~1e-13 of the largest diagonal: a mode without stiffness.
    let lu = k.clone().lu();
    let min_pivot = lu
        .u()
        .diagonal()
        .iter()
        .fold(f64::INFINITY, |m, v| m.min(v.abs()));
    if min_pivot > 1e-13 * kmax {
        if let Some(x) = lu.solve(r).filter(ok) {
            return Some(x);
        }
    }
    let mut lambda = 1e-10;
    while lambda <= 1.0 {
        let mut kr = k.clone();
        for i in 0..k.nrows() {
            let d = k[(i, i)].abs();
            kr[(i, i)] += lambda * if d > 0.0 { d } else { kmax.max(1.0) };
        }
        if let Some(x) = kr.lu().solve(r).filter(ok) {
            return Some(x);
        }
        lambda *= 10.0;
    }
    None
}

/// A P + Pᵀ... = A P + P Aᵀ + Q with every product split exactly (FMA) and the sums
/// compensated (Neumaier), so the result is accurate to rounding of the residual itself.
pub fn accurate_residual(a: &DMatrix<f64>, p: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    // A0 is sparse (identity block, filter blocks): only its nonzeros enter the sums, which
    // is exact and ~3× cheaper.
    let nz: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&k| a[(i, k)] != 0.0)
                .map(|k| (k, a[(i, k)]))
                .collect()
        })
        .collect();
    DMatrix::from_fn(n, n, |i, j| {
        let (mut sum, mut comp) = (q[(i, j)], 0.0);
        let mut add = |x: f64| {
            let t = sum + x;
            comp += if sum.abs() >= x.abs() {
                (sum - t) + x
            } else {
                (x - t) + sum
            };
            sum = t;
        };
        let mut term = |u: f64, v: f64| {
            let prod = u * v;
            add(prod);
            add(u.mul_add(v, -prod));
        };
        for &(k, aik) in &nz[i] {
            term(aik, p[(k, j)]);
        }
        for &(k, ajk) in &nz[j] {
            term(p[(i, k)], ajk);
        }
        sum + comp
    })
}
