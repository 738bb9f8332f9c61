//! The doubling iteration of Davison and Man (eq. 7.57) on an exact Cayley discretization,
//! kept as an independent cross-check of Bartels–Stewart.

use nalgebra::{DMatrix, Schur};
use serde::{Deserialize, Serialize};

use super::error::{check_finite, check_shape, check_square, symmetric_part, LyapunovError};
use super::schur::RealSchur;

/// Options of the doubling solver [`solve_continuous_lyapunov_doubling`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DoublingOptions {
    /// Maximum number of doublings (each squares the discrete transition matrix).
    pub max_iterations: usize,
    /// Convergence when ‖A_k‖_F² ≤ `tolerance`, which bounds the neglected tail relative to
    /// ‖P‖.
    pub tolerance: f64,
    /// Cayley shift p > 0 [1/s]; `None` picks √(min|λ| · max|λ|) over the eigenvalues of A.
    pub shift: Option<f64>,
}

impl Default for DoublingOptions {
    fn default() -> Self {
        Self {
            max_iterations: 64,
            tolerance: 1e-15,
            shift: None,
        }
    }
}

/// Solves A P + P Aᵀ + Q = 0 by the doubling iteration of Davison and Man (eq. 7.57), as an
/// independent cross-check of [`solve_continuous_lyapunov`](super::solve_continuous_lyapunov).
///
/// The seed (§7.6.3 and SUBROUTINE POWER of App. VIII) iterates
/// P_{k+1} = Γ^(2^k) P_k (Γ^(2^k))ᵀ + P_k from P_0 = h₀ Q with Γ a (2,2) Padé approximation of
/// e^(A h₀), h₀ = 1e-4…1e-6, and stops after a fixed 21 doublings without a convergence test;
/// that is accurate only to O(h₀) and not reproduced literally here. Instead the continuous
/// equation is mapped *exactly* to a discrete (Stein) equation by the Cayley transform with
/// shift p > 0,
///
/// ```text
/// A_d = (pI − A)⁻¹ (pI + A),   Q_d = 2p (pI − A)⁻¹ Q (pI − A)⁻ᵀ,   P = A_d P A_dᵀ + Q_d,
/// ```
///
/// (the same P), which is then summed by doubling, P ← P + A_k P A_kᵀ, A_{k+1} = A_k²,
/// until ‖A_{k+1}‖_F² ≤ `options.tolerance`. The spectral radius of A_d is
/// max |(p + λ)/(p − λ)| < 1 for stable A, and convergence is quadratic once ‖A_k‖ < 1; a
/// lightly damped pair with damping ratio ζ needs about log₂(ln(1/ε)/ζ) doublings.
///
/// Errors: the same validation and stability check as
/// [`solve_continuous_lyapunov`](super::solve_continuous_lyapunov), and
/// [`LyapunovError::NotConverged`] after `options.max_iterations` doublings.
pub fn solve_continuous_lyapunov_doubling(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    options: &DoublingOptions,
) -> Result<DMatrix<f64>, LyapunovError> {
    let n = check_square(a, "A")?;
    check_shape(q, "Q", n, n)?;
    check_finite(a, "A")?;
    check_finite(q, "Q")?;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let schur = RealSchur::new(a)?;
    schur.check_stable()?;

    let shift = match options.shift {
        Some(p) if p > 0.0 && p.is_finite() => p,
        Some(bad) => return Err(LyapunovError::InvalidShift { shift: bad }),
        None => {
            let eig = Schur::try_new(a.clone(), f64::EPSILON, 1000 * n)
                .ok_or(LyapunovError::SchurFailed { dim: n })?
                .complex_eigenvalues();
            let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
            for l in eig.iter() {
                let m = l.norm();
                lo = lo.min(m);
                hi = hi.max(m);
            }
            (lo * hi).sqrt()
        }
    };
    if !(shift > 0.0 && shift.is_finite()) {
        return Err(LyapunovError::Singular {
            what: "the Cayley shift (eigenvalue moduli)",
        });
    }

    let eye = DMatrix::<f64>::identity(n, n);
    let minus = &eye * shift - a; // pI − A
    let plus = &eye * shift + a; // pI + A
    let lu = minus.lu();
    let mut ak = lu.solve(&plus).ok_or(LyapunovError::Singular {
        what: "the Cayley transform (pI - A)",
    })?;
    let z = lu
        .solve(&symmetric_part(q))
        .ok_or(LyapunovError::Singular {
            what: "the Cayley transform (pI - A)",
        })?;
    let zt = lu.solve(&z.transpose()).ok_or(LyapunovError::Singular {
        what: "the Cayley transform (pI - A)",
    })?;
    let mut p = symmetric_part(&zt) * (2.0 * shift);

    let mut tail = f64::INFINITY;
    for k in 0..options.max_iterations {
        let delta = &ak * &p * ak.transpose();
        p += delta;
        ak = &ak * &ak;
        tail = ak.norm_squared();
        if !tail.is_finite() {
            return Err(LyapunovError::NotConverged {
                iterations: k + 1,
                tail_bound: tail,
            });
        }
        if tail <= options.tolerance {
            return Ok(symmetric_part(&p));
        }
    }
    Err(LyapunovError::NotConverged {
        iterations: options.max_iterations,
        tail_bound: tail,
    })
}
