//! Continuous Lyapunov equations, stationary covariances and response PSDs (§7.6, eqs. 7.50–7.57).
//!
//! A linear system ẋ = A x + B w driven by white noise with
//! E[w(t) w(t + τ)ᵀ] = W δ(τ) has, once A is stable, a stationary covariance
//! P = E[x xᵀ] that solves the continuous Lyapunov equation (eq. 7.56)
//!
//! ```text
//! A P + P Aᵀ + B W Bᵀ = 0.
//! ```
//!
//! Two independent solvers are provided:
//!
//! * [`solve_continuous_lyapunov`]: Bartels–Stewart on the real Schur form of A (one
//!   orthogonal reduction, then a block back-substitution over the 1×1 and 2×2 diagonal blocks
//!   of the quasi-triangular factor). This is the one to use.
//! * [`solve_continuous_lyapunov_doubling`]: the doubling iteration of Davison and Man that the
//!   seed used (eq. 7.57), on an exact Cayley (bilinear) discretization, kept to cross-check
//!   the first.
//!
//! # PSD convention
//!
//! Every PSD in this module (and in `track_psd`) is in the **seed convention**
//! ([`PsdConvention::Seed`]): two-sided, per rad/s, the Fourier transform of the covariance
//! without a 1/2π factor, S(ω) = ∫ R(τ) e^(−jωτ) dτ. It is the one in which the seed writes
//! eqs. 3.8–3.9 (S = S_w |H|², with S_w equal to the intensity of E[w w] = S_w δ) and it makes
//! the response PSD exactly S_y(ω) = G(jω) W G(jω)ᴴ with no scale factor. Under it the variance
//! is
//!
//! ```text
//! σ² = (1/2π) ∫_{−∞}^{∞} S(ω) dω = (1/π) ∫_0^∞ S(ω) dω,
//! ```
//!
//! and white noise of intensity W has the flat level S_w = W. To report in another convention,
//! multiply by [`PsdConvention::scale_from_seed`] (see the table there); e.g. the one-sided PSD
//! per Hz is G(f) = 2 S(2πf), whose plain integral over f ≥ 0 is the variance.
//!
//! Matrices use nalgebra's `DMatrix<f64>`; complex values use `nalgebra::Complex<f64>`.

//!
//! Layout: `bartels_stewart` and `doubling` are the two solvers, `response_psd` the
//! frequency-domain side, `schur` the real Schur form they share, and `error` the failure
//! type with the input checks.

mod bartels_stewart;
mod convention;
mod doubling;
mod error;
mod response_psd;
mod schur;
#[cfg(test)]
mod tests;

use nalgebra::DMatrix;

pub(crate) use bartels_stewart::bartels_stewart;
pub use bartels_stewart::{balance, solve_continuous_lyapunov};
pub use convention::PsdConvention;
pub use doubling::{solve_continuous_lyapunov_doubling, DoublingOptions};
pub use error::LyapunovError;
use error::{check_finite, check_shape, check_square, symmetric_part};
pub use response_psd::{response_psd, ResponsePsd};

/// Relative residual ‖A P + P Aᵀ + Q‖_F / ‖Q‖_F of a Lyapunov solution.
///
/// If ‖Q‖_F = 0 the absolute residual ‖A P + P Aᵀ‖_F is returned. If the shapes do not
/// match (A, P, Q all n×n) the result is NaN.
pub fn relative_residual(a: &DMatrix<f64>, p: &DMatrix<f64>, q: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    let square = |m: &DMatrix<f64>| m.nrows() == n && m.ncols() == n;
    if !(square(a) && square(p) && square(q)) {
        return f64::NAN;
    }
    let ap = a * p;
    let r = &ap + ap.transpose() + q;
    let qn = q.norm();
    if qn == 0.0 {
        r.norm()
    } else {
        r.norm() / qn
    }
}

/// Stationary covariance P = E[x xᵀ] of ẋ = A x + B w with E[w(t) w(t+τ)ᵀ] = W δ(τ):
/// the solution of A P + P Aᵀ + B W Bᵀ = 0 (eqs. 7.52–7.56), by [`solve_continuous_lyapunov`].
///
/// B is n×m and W m×m (the seed's D of eq. 3.14 for the track filter). In the seed
/// convention W is also the flat two-sided PSD level of w per rad/s; the diagonal of P equals
/// (1/π) ∫_0^∞ of the auto PSDs computed by [`ResponsePsd`] with C = I.
pub fn stationary_covariance(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    w: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LyapunovError> {
    let n = check_square(a, "A")?;
    let m = check_square(w, "W")?;
    check_shape(b, "B", n, m)?;
    check_finite(b, "B")?;
    check_finite(w, "W")?;
    let q = b * symmetric_part(w) * b.transpose();
    solve_continuous_lyapunov(a, &q)
}
