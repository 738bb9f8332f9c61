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

use std::fmt;

use nalgebra::{Complex, DMatrix, Schur};
use serde::{Deserialize, Serialize};

/// A PSD convention: sidedness, frequency unit and normalization.
///
/// The library computes every PSD in [`PsdConvention::Seed`]; the other variants are for
/// reporting. With W the white-noise intensity (E[w(t) w(t+τ)] = W δ(τ)), S a PSD in the
/// seed convention evaluated at ω [rad/s], and f = ω / 2π in Hz:
///
/// | convention | value at the same physical frequency | white-noise level | variance |
/// |---|---|---|---|
/// | `Seed` | S(ω) | W | (1/2π) ∫_{−∞}^{∞} S dω = (1/π) ∫_0^∞ S dω |
/// | `TwoSidedPerRadS` | Φ(ω) = S(ω) / 2π | W / 2π | ∫_{−∞}^{∞} Φ dω |
/// | `OneSidedPerRadS` | G(ω) = S(ω) / π | W / π | ∫_0^∞ G dω |
/// | `OneSidedPerHz` | G(f) = 2 S(2πf) | 2 W | ∫_0^∞ G df |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PsdConvention {
    /// Two-sided, per rad/s, S(ω) = ∫ R(τ) e^(−jωτ) dτ (the seed's eqs. 3.8–3.9); the
    /// library's own convention.
    #[default]
    Seed,
    /// Two-sided, per rad/s, normalized: Φ(ω) = (1/2π) ∫ R(τ) e^(−jωτ) dτ.
    TwoSidedPerRadS,
    /// One-sided (ω ≥ 0), per rad/s.
    OneSidedPerRadS,
    /// One-sided (f ≥ 0), per Hz.
    OneSidedPerHz,
}

impl PsdConvention {
    /// Factor that turns a seed-convention PSD value into this convention's value at the same
    /// physical frequency (for `OneSidedPerHz`, evaluate the seed PSD at ω = 2πf).
    pub fn scale_from_seed(self) -> f64 {
        match self {
            PsdConvention::Seed => 1.0,
            PsdConvention::TwoSidedPerRadS => 1.0 / (2.0 * std::f64::consts::PI),
            PsdConvention::OneSidedPerRadS => 1.0 / std::f64::consts::PI,
            PsdConvention::OneSidedPerHz => 2.0,
        }
    }

    /// Flat PSD level, in this convention, of white noise of intensity `w`
    /// (E[w(t) w(t+τ)] = w δ(τ)).
    pub fn white_noise_level(self, w: f64) -> f64 {
        w * self.scale_from_seed()
    }

    /// Frequency in rad/s at which to evaluate a seed-convention PSD for the abscissa `x` of
    /// this convention (`x` in Hz for `OneSidedPerHz`, in rad/s otherwise).
    pub fn omega_of(self, x: f64) -> f64 {
        match self {
            PsdConvention::OneSidedPerHz => 2.0 * std::f64::consts::PI * x,
            _ => x,
        }
    }
}

/// Why a Lyapunov solve or a response-PSD evaluation failed.
#[derive(Debug, Clone, PartialEq)]
pub enum LyapunovError {
    /// A matrix that must be square is not.
    NotSquare {
        /// Which matrix (`"A"`, `"Q"`, `"W"`).
        what: &'static str,
        /// Its rows.
        rows: usize,
        /// Its columns.
        cols: usize,
    },
    /// Two matrices have incompatible shapes.
    DimensionMismatch {
        /// Which matrix has the wrong shape.
        what: &'static str,
        /// The shape it should have (rows, cols).
        expected: (usize, usize),
        /// The shape it has.
        found: (usize, usize),
    },
    /// A matrix holds a NaN or an infinity.
    NonFinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A is not stable: some eigenvalue has a real part ≥ 0, so no stationary covariance
    /// exists.
    Unstable {
        /// The largest real part among the eigenvalues of A.
        max_real_part: f64,
    },
    /// The real Schur decomposition of A did not converge.
    SchurFailed {
        /// Order of A.
        dim: usize,
    },
    /// A diagonal block of the Bartels–Stewart back-substitution was numerically singular
    /// (λ_i + λ_j ≈ 0 for two eigenvalues of A).
    SingularBlock {
        /// First row of the block of the transformed solution.
        row: usize,
        /// First column of the block.
        col: usize,
    },
    /// A linear solve with a numerically singular matrix (e.g. the Cayley transform).
    Singular {
        /// What was being solved.
        what: &'static str,
    },
    /// The Cayley shift of [`DoublingOptions::shift`] must be finite and > 0.
    InvalidShift {
        /// The shift given [1/s].
        shift: f64,
    },
    /// The doubling iteration did not converge within its iteration limit.
    NotConverged {
        /// Iterations performed.
        iterations: usize,
        /// ‖A_k‖_F² at the last iteration (the tail bound relative to ‖P‖).
        tail_bound: f64,
    },
    /// jωI − A is numerically singular at this frequency.
    SingularResolvent {
        /// The frequency [rad/s].
        omega: f64,
    },
}

impl fmt::Display for LyapunovError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LyapunovError::NotSquare { what, rows, cols } => {
                write!(f, "{what} must be square, it is {rows}x{cols}")
            }
            LyapunovError::DimensionMismatch {
                what,
                expected,
                found,
            } => write!(
                f,
                "{what} must be {}x{}, it is {}x{}",
                expected.0, expected.1, found.0, found.1
            ),
            LyapunovError::NonFinite { what } => write!(f, "{what} holds a NaN or an infinity"),
            LyapunovError::Unstable { max_real_part } => write!(
                f,
                "A is not stable: the largest real part of its eigenvalues is {max_real_part:e} (must be < 0)"
            ),
            LyapunovError::SchurFailed { dim } => {
                write!(f, "the real Schur decomposition of the {dim}x{dim} matrix A did not converge")
            }
            LyapunovError::SingularBlock { row, col } => write!(
                f,
                "singular diagonal block at ({row}, {col}) in the Bartels-Stewart substitution"
            ),
            LyapunovError::Singular { what } => write!(f, "singular matrix in {what}"),
            LyapunovError::InvalidShift { shift } => {
                write!(f, "the Cayley shift must be finite and > 0, got {shift}")
            }
            LyapunovError::NotConverged {
                iterations,
                tail_bound,
            } => write!(
                f,
                "doubling iteration did not converge in {iterations} iterations (tail bound {tail_bound:e})"
            ),
            LyapunovError::SingularResolvent { omega } => {
                write!(f, "j*omega*I - A is singular at omega = {omega} rad/s")
            }
        }
    }
}

impl std::error::Error for LyapunovError {}

fn check_square(m: &DMatrix<f64>, what: &'static str) -> Result<usize, LyapunovError> {
    if m.nrows() != m.ncols() {
        return Err(LyapunovError::NotSquare {
            what,
            rows: m.nrows(),
            cols: m.ncols(),
        });
    }
    Ok(m.nrows())
}

fn check_shape(
    m: &DMatrix<f64>,
    what: &'static str,
    rows: usize,
    cols: usize,
) -> Result<(), LyapunovError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(LyapunovError::DimensionMismatch {
            what,
            expected: (rows, cols),
            found: (m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), LyapunovError> {
    if m.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LyapunovError::NonFinite { what })
    }
}

fn symmetric_part(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Real Schur form A = U T Uᵀ with T upper quasi-triangular, and the diagonal blocks of T as
/// (first index, size) with size 1 or 2.
struct RealSchur {
    u: DMatrix<f64>,
    t: DMatrix<f64>,
    blocks: Vec<(usize, usize)>,
}

impl RealSchur {
    fn new(a: &DMatrix<f64>) -> Result<Self, LyapunovError> {
        let n = a.nrows();
        let schur = Schur::try_new(a.clone(), f64::EPSILON, 1000 * n.max(1))
            .ok_or(LyapunovError::SchurFailed { dim: n })?;
        let (u, t) = schur.unpack();
        let mut blocks = Vec::with_capacity(n);
        let mut k = 0;
        while k < n {
            if k + 1 < n && t[(k + 1, k)] != 0.0 {
                // A 2x2 block must not be followed by a coupled row.
                if k + 2 < n && t[(k + 2, k + 1)] != 0.0 {
                    return Err(LyapunovError::SchurFailed { dim: n });
                }
                blocks.push((k, 2));
                k += 2;
            } else {
                blocks.push((k, 1));
                k += 1;
            }
        }
        Ok(Self { u, t, blocks })
    }

    /// Largest real part of the eigenvalues of T (and so of A).
    fn max_real_part(&self) -> f64 {
        let t = &self.t;
        let mut max_re = f64::NEG_INFINITY;
        for &(k, size) in &self.blocks {
            let re = if size == 1 {
                t[(k, k)]
            } else {
                let (a, b, c, d) = (t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
                let half_trace = 0.5 * (a + d);
                let half_diff = 0.5 * (a - d);
                let disc = half_diff * half_diff + b * c;
                if disc > 0.0 {
                    half_trace + disc.sqrt()
                } else {
                    half_trace
                }
            };
            // NaN compares false: keep it visible as the maximum.
            if re.is_nan() || re > max_re {
                max_re = re;
            }
        }
        max_re
    }

    fn check_stable(&self) -> Result<(), LyapunovError> {
        let max_re = self.max_real_part();
        // Written so that a NaN is rejected too.
        if max_re < 0.0 {
            Ok(())
        } else {
            Err(LyapunovError::Unstable {
                max_real_part: max_re,
            })
        }
    }
}

/// Solves the small Sylvester equation T11 Y + Y T22ᵀ = R for a p×q block (p, q ∈ {1, 2}) by
/// Gaussian elimination with partial pivoting on its Kronecker form
/// (I_q ⊗ T11 + T22 ⊗ I_p) vec(Y) = vec(R). Returns `None` if singular.
// Index loops mirror the Kronecker-product formula term by term.
#[allow(clippy::needless_range_loop)]
fn solve_small_sylvester(
    t11: &[[f64; 2]; 2],
    p: usize,
    t22: &[[f64; 2]; 2],
    q: usize,
    r: &[[f64; 2]; 2],
) -> Option<[[f64; 2]; 2]> {
    let dim = p * q;
    let mut k = [[0.0f64; 5]; 4];
    // Unknown index (row i, col j) -> i + p * j (column-major vec).
    for j in 0..q {
        for i in 0..p {
            let row = i + p * j;
            for jj in 0..q {
                for ii in 0..p {
                    let col = ii + p * jj;
                    let mut v = 0.0;
                    if j == jj {
                        v += t11[i][ii];
                    }
                    if i == ii {
                        v += t22[j][jj];
                    }
                    k[row][col] = v;
                }
            }
            k[row][4] = r[i][j];
        }
    }
    let scale = k
        .iter()
        .take(dim)
        .flat_map(|row| row.iter().take(dim))
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    for c in 0..dim {
        let mut piv = c;
        for rr in (c + 1)..dim {
            if k[rr][c].abs() > k[piv][c].abs() {
                piv = rr;
            }
        }
        if k[piv][c].abs() <= 1e3 * f64::EPSILON * scale {
            return None;
        }
        k.swap(c, piv);
        for rr in (c + 1)..dim {
            let l = k[rr][c] / k[c][c];
            if l != 0.0 {
                for cc in c..dim {
                    k[rr][cc] -= l * k[c][cc];
                }
                k[rr][4] -= l * k[c][4];
            }
        }
    }
    let mut x = [0.0f64; 4];
    for c in (0..dim).rev() {
        let mut s = k[c][4];
        for cc in (c + 1)..dim {
            s -= k[c][cc] * x[cc];
        }
        x[c] = s / k[c][c];
    }
    let mut y = [[0.0f64; 2]; 2];
    for j in 0..q {
        for i in 0..p {
            y[i][j] = x[i + p * j];
        }
    }
    Some(y)
}

/// Solves the continuous Lyapunov equation A P + P Aᵀ + Q = 0 (eq. 7.56) by Bartels–Stewart.
///
/// A is reduced to its real Schur form A = U T Uᵀ (T upper quasi-triangular with 1×1 blocks
/// for real eigenvalues and 2×2 blocks for complex pairs); the transformed equation
/// T Y + Y Tᵀ = −Uᵀ Q U is solved block by block from the bottom-right corner, each block a
/// 1×1, 1×2, 2×1 or 2×2 Sylvester system; then P = U Y Uᵀ.
///
/// The orthogonal transformation is normwise accurate, so variances much smaller than the
/// largest one (e.g. displacements next to velocities in a stiff vehicle model) would only get
/// absolute accuracy ε‖P‖. When the diagonal of the first solution spans more than a decade,
/// the states are therefore rescaled by s_i = √P_ii (A → S⁻¹AS, Q → S⁻¹QS⁻¹) and the
/// equation is solved once more, which gives each entry accuracy relative to √(P_ii P_jj).
///
/// A must be stable (all eigenvalues with negative real part), otherwise
/// [`LyapunovError::Unstable`] names the largest real part. Q is used through its symmetric
/// part and the symmetric part of the solution is returned. For Q = B W Bᵀ the result is the
/// stationary covariance of ẋ = A x + B w, E[w(t) w(t+τ)ᵀ] = W δ(τ) (see
/// [`stationary_covariance`]).
///
/// Cost O(n³); for n = 27 a fraction of a millisecond.
pub fn solve_continuous_lyapunov(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LyapunovError> {
    let n = check_square(a, "A")?;
    check_shape(q, "Q", n, n)?;
    check_finite(a, "A")?;
    check_finite(q, "Q")?;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    // Balance first (diagonal similarity, powers of two, as LAPACK's gebal): the vehicle's
    // A0 mixes displacements, velocities and filter states with entries from 1e-2 to 1e6,
    // which otherwise spoils the Schur form (spurious "unstable" eigenvalues were seen).
    let d = balance(a);
    let a = &DMatrix::from_fn(n, n, |i, j| a[(i, j)] * d[j] / d[i]);
    let qs = symmetric_part(q);
    let qs = DMatrix::from_fn(n, n, |i, j| qs[(i, j)] / (d[i] * d[j]));
    let unbalance = |p: DMatrix<f64>| DMatrix::from_fn(n, n, |i, j| p[(i, j)] * d[i] * d[j]);
    let first = bartels_stewart(a, &qs)?;

    // Diagonal equilibration pass.
    let dmax = first.diagonal().iter().fold(0.0f64, |m, v| m.max(*v));
    if !(dmax > 0.0 && dmax.is_finite()) {
        return Ok(unbalance(first));
    }
    let floor = dmax * 1e-24;
    let s: Vec<f64> = first
        .diagonal()
        .iter()
        .map(|v| v.max(floor).sqrt())
        .collect();
    let (smin, smax) = s.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    });
    if smax <= 10.0 * smin {
        return Ok(unbalance(first));
    }
    let a_scaled = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * s[j] / s[i]);
    let q_scaled = DMatrix::from_fn(n, n, |i, j| qs[(i, j)] / (s[i] * s[j]));
    let p_scaled = bartels_stewart(&a_scaled, &q_scaled)?;
    Ok(unbalance(DMatrix::from_fn(n, n, |i, j| {
        p_scaled[(i, j)] * (s[i] * s[j])
    })))
}

/// Diagonal scaling d (powers of two) such that D⁻¹ A D has rows and columns of comparable
/// norm (Parlett–Reinsch balancing, the off-diagonal part only).
pub fn balance(a: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut d = vec![1.0f64; n];
    let mut converged = false;
    let mut sweeps = 0;
    while !converged && sweeps < 100 {
        converged = true;
        sweeps += 1;
        for i in 0..n {
            let (mut c, mut r) = (0.0f64, 0.0f64);
            for j in 0..n {
                if j != i {
                    c += (a[(j, i)] * d[i] / d[j]).abs();
                    r += (a[(i, j)] * d[j] / d[i]).abs();
                }
            }
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let (mut f, s) = (1.0f64, c + r);
            let (mut cc, mut rr) = (c, r);
            while cc < rr / 2.0 {
                cc *= 2.0;
                rr /= 2.0;
                f *= 2.0;
            }
            while cc >= rr * 2.0 {
                cc /= 2.0;
                rr *= 2.0;
                f /= 2.0;
            }
            if cc + rr < 0.95 * s {
                converged = false;
                d[i] *= f;
            }
        }
    }
    d
}

/// Bartels–Stewart core for a validated, non-empty A and a symmetric Q.
pub(crate) fn bartels_stewart(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LyapunovError> {
    let n = a.nrows();
    let schur = RealSchur::new(a)?;
    schur.check_stable()?;
    let (u, t, blocks) = (&schur.u, &schur.t, &schur.blocks);

    // Transformed right-hand side: T Y + Y Tᵀ = −C, C = Uᵀ Q U.
    let c = u.transpose() * q * u;
    let mut y = DMatrix::<f64>::zeros(n, n);

    // Upper blocks (I, J ≥ I), rows from the bottom, columns from the right; the lower blocks
    // are mirrored as they are found, so every block used on the right-hand side is known.
    for bi in (0..blocks.len()).rev() {
        let (i0, p) = blocks[bi];
        let i_end = i0 + p;
        for bj in (bi..blocks.len()).rev() {
            let (j0, qn) = blocks[bj];
            let j_end = j0 + qn;
            // R = −C_IJ − T[I, >I] Y[>I, J] − Y[I, >J] T[J, >J]ᵀ
            let mut r = [[0.0f64; 2]; 2];
            for (ii, row) in r.iter_mut().enumerate().take(p) {
                for (jj, val) in row.iter_mut().enumerate().take(qn) {
                    let gi = i0 + ii;
                    let gj = j0 + jj;
                    let mut s = -c[(gi, gj)];
                    for k in i_end..n {
                        s -= t[(gi, k)] * y[(k, gj)];
                    }
                    for k in j_end..n {
                        s -= y[(gi, k)] * t[(gj, k)];
                    }
                    *val = s;
                }
            }
            let mut t11 = [[0.0f64; 2]; 2];
            for (ii, row) in t11.iter_mut().enumerate().take(p) {
                for (kk, val) in row.iter_mut().enumerate().take(p) {
                    *val = t[(i0 + ii, i0 + kk)];
                }
            }
            let mut t22 = [[0.0f64; 2]; 2];
            for (jj, row) in t22.iter_mut().enumerate().take(qn) {
                for (kk, val) in row.iter_mut().enumerate().take(qn) {
                    *val = t[(j0 + jj, j0 + kk)];
                }
            }
            let blk = solve_small_sylvester(&t11, p, &t22, qn, &r)
                .ok_or(LyapunovError::SingularBlock { row: i0, col: j0 })?;
            for (ii, row) in blk.iter().enumerate().take(p) {
                for (jj, val) in row.iter().enumerate().take(qn) {
                    y[(i0 + ii, j0 + jj)] = *val;
                    y[(j0 + jj, i0 + ii)] = *val;
                }
            }
        }
    }
    let p_mat = u * y * u.transpose();
    Ok(symmetric_part(&p_mat))
}

/// Options of the doubling solver [`solve_continuous_lyapunov_doubling`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
/// independent cross-check of [`solve_continuous_lyapunov`].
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
/// Errors: the same validation and stability check as [`solve_continuous_lyapunov`], and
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

/// Output PSDs of y = C x for ẋ = A x + B w, E[w(t) w(t+τ)ᵀ] = W δ(τ), over frequency.
///
/// In the seed convention ([`PsdConvention::Seed`]: two-sided, per rad/s, no 1/2π),
///
/// ```text
/// S_y(ω) = G(jω) W G(jω)ᴴ,   G(jω) = C (jωI − A)⁻¹ B,
/// ```
///
/// equal to C (jωI − A)⁻¹ B W Bᵀ (−jωI − Aᵀ)⁻¹ Cᵀ, so that
/// (1/π) ∫_0^∞ Re S_y(ω) dω = C P Cᵀ with P from [`stationary_covariance`]. Multiply by
/// [`PsdConvention::scale_from_seed`] to report in another convention.
///
/// Construction computes the real Schur form A = U T Uᵀ once (it also checks stability);
/// each frequency then solves the upper-Hessenberg system (jωI − T) X = Uᵀ B by Gaussian
/// elimination with adjacent-row pivoting in O(n² m), so a 27-state, 3-input system costs a
/// few microseconds per frequency.
#[derive(Debug, Clone)]
pub struct ResponsePsd {
    n: usize,
    m: usize,
    p: usize,
    /// Quasi-triangular Schur factor T, row-major n×n.
    t: Vec<f64>,
    /// Uᵀ B, row-major n×m.
    ub: Vec<f64>,
    /// C U, row-major p×n.
    cu: Vec<f64>,
    /// Symmetric part of W, row-major m×m.
    w: Vec<f64>,
}

/// Reusable buffers of one frequency evaluation.
struct Work {
    mat: Vec<Complex<f64>>,
    rhs: Vec<Complex<f64>>,
    g: Vec<Complex<f64>>,
    gw: Vec<Complex<f64>>,
}

impl ResponsePsd {
    /// Prepares the evaluation for A (n×n, stable), B (n×m), C (p×n) and the white-noise
    /// intensity W (m×m, used through its symmetric part).
    ///
    /// Errors on shapes, non-finite entries, a failed Schur decomposition, or an unstable A
    /// (a stationary PSD needs a stable system).
    pub fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        w: &DMatrix<f64>,
    ) -> Result<Self, LyapunovError> {
        let n = check_square(a, "A")?;
        let m = check_square(w, "W")?;
        check_shape(b, "B", n, m)?;
        let p = c.nrows();
        check_shape(c, "C", p, n)?;
        check_finite(a, "A")?;
        check_finite(b, "B")?;
        check_finite(c, "C")?;
        check_finite(w, "W")?;
        let ws = symmetric_part(w);
        let w_rm: Vec<f64> = (0..m)
            .flat_map(|i| (0..m).map(move |j| (i, j)))
            .map(|(i, j)| ws[(i, j)])
            .collect();
        if n == 0 {
            return Ok(Self {
                n,
                m,
                p,
                t: Vec::new(),
                ub: Vec::new(),
                cu: Vec::new(),
                w: w_rm,
            });
        }
        let schur = RealSchur::new(a)?;
        schur.check_stable()?;
        let ub = schur.u.transpose() * b;
        let cu = c * &schur.u;
        let row_major = |mat: &DMatrix<f64>| -> Vec<f64> {
            let (r, cc) = mat.shape();
            (0..r)
                .flat_map(|i| (0..cc).map(move |j| (i, j)))
                .map(|(i, j)| mat[(i, j)])
                .collect()
        };
        Ok(Self {
            n,
            m,
            p,
            t: row_major(&schur.t),
            ub: row_major(&ub),
            cu: row_major(&cu),
            w: w_rm,
        })
    }

    /// Number of states n.
    pub fn states(&self) -> usize {
        self.n
    }

    /// The eigenvalues of A (poles of the response), from the 1×1 and 2×2 diagonal blocks of
    /// the Schur factor; a response peak lies near |Im λ| of a lightly damped pair.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        let (n, t) = (self.n, &self.t);
        let mut out = Vec::with_capacity(n);
        let mut k = 0;
        while k < n {
            if k + 1 < n && t[(k + 1) * n + k] != 0.0 {
                let (a, b, c, d) = (
                    t[k * n + k],
                    t[k * n + k + 1],
                    t[(k + 1) * n + k],
                    t[(k + 1) * n + k + 1],
                );
                let half_trace = 0.5 * (a + d);
                let half_diff = 0.5 * (a - d);
                let disc = half_diff * half_diff + b * c;
                if disc >= 0.0 {
                    out.push(Complex::new(half_trace + disc.sqrt(), 0.0));
                    out.push(Complex::new(half_trace - disc.sqrt(), 0.0));
                } else {
                    out.push(Complex::new(half_trace, (-disc).sqrt()));
                    out.push(Complex::new(half_trace, -(-disc).sqrt()));
                }
                k += 2;
            } else {
                out.push(Complex::new(t[k * n + k], 0.0));
                k += 1;
            }
        }
        out
    }

    /// Number of noise inputs m.
    pub fn inputs(&self) -> usize {
        self.m
    }

    /// Number of outputs p.
    pub fn outputs(&self) -> usize {
        self.p
    }

    fn work(&self) -> Work {
        let zero = Complex::new(0.0, 0.0);
        Work {
            mat: vec![zero; self.n * self.n],
            rhs: vec![zero; self.n * self.m],
            g: vec![zero; self.p * self.m],
            gw: vec![zero; self.p * self.m],
        }
    }

    /// G(jω) = C (jωI − A)⁻¹ B into `work.g` (row-major p×m).
    fn transfer_into(&self, omega: f64, work: &mut Work) -> Result<(), LyapunovError> {
        let (n, m, p) = (self.n, self.m, self.p);
        let zero = Complex::new(0.0, 0.0);
        if n == 0 {
            work.g.iter_mut().for_each(|g| *g = zero);
            return Ok(());
        }
        let mat = &mut work.mat;
        let rhs = &mut work.rhs;
        // M = jωI − T (upper Hessenberg), RHS = Uᵀ B.
        for i in 0..n {
            let lo = i.saturating_sub(1);
            for j in lo..n {
                mat[i * n + j] = Complex::new(-self.t[i * n + j], 0.0);
            }
            mat[i * n + i].im += omega;
        }
        for (r, v) in rhs.iter_mut().zip(self.ub.iter()) {
            *r = Complex::new(*v, 0.0);
        }
        // Elimination with partial pivoting between rows k and k+1.
        for k in 0..n.saturating_sub(1) {
            let below = mat[(k + 1) * n + k];
            if below.norm_sqr() > mat[k * n + k].norm_sqr() {
                for j in k..n {
                    mat.swap(k * n + j, (k + 1) * n + j);
                }
                for j in 0..m {
                    rhs.swap(k * m + j, (k + 1) * m + j);
                }
            }
            let piv = mat[k * n + k];
            if piv.norm_sqr() == 0.0 {
                return Err(LyapunovError::SingularResolvent { omega });
            }
            let l = mat[(k + 1) * n + k] / piv;
            if l != zero {
                for j in (k + 1)..n {
                    let v = mat[k * n + j];
                    mat[(k + 1) * n + j] -= l * v;
                }
                for j in 0..m {
                    let v = rhs[k * m + j];
                    rhs[(k + 1) * m + j] -= l * v;
                }
            }
        }
        // Back substitution on the upper triangle, row i of X from rows k > i.
        for i in (0..n).rev() {
            let d = mat[i * n + i];
            if d.norm_sqr() == 0.0 || !d.re.is_finite() || !d.im.is_finite() {
                return Err(LyapunovError::SingularResolvent { omega });
            }
            let (head, tail) = rhs.split_at_mut((i + 1) * m);
            let row = &mut head[i * m..];
            for k in (i + 1)..n {
                let mik = mat[i * n + k];
                let xk = &tail[(k - i - 1) * m..(k - i) * m];
                for (r, x) in row.iter_mut().zip(xk) {
                    *r -= mik * x;
                }
            }
            let inv = Complex::new(1.0, 0.0) / d;
            for r in row.iter_mut() {
                *r *= inv;
            }
        }
        // G = (C U) X.
        for r in 0..p {
            let g = &mut work.g[r * m..(r + 1) * m];
            g.iter_mut().for_each(|v| *v = zero);
            for k in 0..n {
                let cuk = self.cu[r * n + k];
                if cuk != 0.0 {
                    for (gv, x) in g.iter_mut().zip(&rhs[k * m..(k + 1) * m]) {
                        *gv += x * cuk;
                    }
                }
            }
        }
        Ok(())
    }

    /// G W into `work.gw` (needs `work.g`).
    fn gw_into(&self, work: &mut Work) {
        let (m, p) = (self.m, self.p);
        for r in 0..p {
            for j in 0..m {
                let mut s = Complex::new(0.0, 0.0);
                for k in 0..m {
                    s += work.g[r * m + k] * self.w[k * m + j];
                }
                work.gw[r * m + j] = s;
            }
        }
    }

    /// The frequency response G(jω) = C (jωI − A)⁻¹ B (p×m) at ω [rad/s].
    pub fn transfer(&self, omega: f64) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let mut work = self.work();
        self.transfer_into(omega, &mut work)?;
        Ok(DMatrix::from_row_slice(self.p, self.m, &work.g))
    }

    /// The output PSD matrix S_y(ω) = G W Gᴴ (p×p, Hermitian) at ω [rad/s], seed convention.
    pub fn psd_matrix(&self, omega: f64) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let mut work = self.work();
        self.psd_matrix_with(omega, &mut work)
    }

    fn psd_matrix_with(
        &self,
        omega: f64,
        work: &mut Work,
    ) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let (m, p) = (self.m, self.p);
        self.transfer_into(omega, work)?;
        self.gw_into(work);
        let mut s = DMatrix::from_element(p, p, Complex::new(0.0, 0.0));
        // Hermitian: compute the upper triangle and mirror it.
        for r in 0..p {
            for c in r..p {
                let mut v = Complex::new(0.0, 0.0);
                for k in 0..m {
                    v += work.gw[r * m + k] * work.g[c * m + k].conj();
                }
                if r == c {
                    v.im = 0.0;
                }
                s[(r, c)] = v;
                s[(c, r)] = v.conj();
            }
        }
        Ok(s)
    }

    /// The auto PSDs (diagonal of S_y, real and ≥ 0) at ω [rad/s], seed convention.
    pub fn auto_psd(&self, omega: f64) -> Result<Vec<f64>, LyapunovError> {
        let mut work = self.work();
        let mut out = vec![0.0; self.p];
        self.auto_psd_with(omega, &mut work, &mut out)?;
        Ok(out)
    }

    fn auto_psd_with(
        &self,
        omega: f64,
        work: &mut Work,
        out: &mut [f64],
    ) -> Result<(), LyapunovError> {
        let m = self.m;
        self.transfer_into(omega, work)?;
        self.gw_into(work);
        for (r, o) in out.iter_mut().enumerate() {
            let mut v = 0.0;
            for k in 0..m {
                v += (work.gw[r * m + k] * work.g[r * m + k].conj()).re;
            }
            *o = v.max(0.0);
        }
        Ok(())
    }

    /// Auto PSDs over a grid: row i holds the p auto PSDs at `omegas[i]` [rad/s], seed
    /// convention. Buffers are reused across frequencies.
    pub fn auto_psd_grid(&self, omegas: &[f64]) -> Result<DMatrix<f64>, LyapunovError> {
        let mut work = self.work();
        let mut out = DMatrix::zeros(omegas.len(), self.p);
        let mut row = vec![0.0; self.p];
        for (i, &w) in omegas.iter().enumerate() {
            self.auto_psd_with(w, &mut work, &mut row)?;
            for (j, v) in row.iter().enumerate() {
                out[(i, j)] = *v;
            }
        }
        Ok(out)
    }

    /// Full PSD matrices S_y(ω) (p×p, Hermitian) over a grid of ω [rad/s], seed convention.
    pub fn psd_matrix_grid(
        &self,
        omegas: &[f64],
    ) -> Result<Vec<DMatrix<Complex<f64>>>, LyapunovError> {
        let mut work = self.work();
        omegas
            .iter()
            .map(|&w| self.psd_matrix_with(w, &mut work))
            .collect()
    }
}

/// Output PSD matrices S_y(ω) = C (jωI − A)⁻¹ B W Bᵀ (−jωI − Aᵀ)⁻¹ Cᵀ over a grid of ω
/// [rad/s], in the seed convention (two-sided, per rad/s, no 1/2π; see the module docs).
///
/// Shorthand for [`ResponsePsd::new`] then [`ResponsePsd::psd_matrix_grid`].
pub fn response_psd(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    omegas: &[f64],
) -> Result<Vec<DMatrix<Complex<f64>>>, LyapunovError> {
    ResponsePsd::new(a, b, c, w)?.psd_matrix_grid(omegas)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Uniform in [-1, 1) from the crate's seeded generator.
    fn symmetric_uniform(rng: &mut Rng) -> f64 {
        rng.uniform() * 2.0 - 1.0
    }

    fn random_matrix(rng: &mut Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| symmetric_uniform(rng))
    }

    fn max_real_eig(a: &DMatrix<f64>) -> f64 {
        let s = RealSchur::new(a).expect("schur");
        s.max_real_part()
    }

    fn complex_pairs(a: &DMatrix<f64>) -> usize {
        let s = RealSchur::new(a).expect("schur");
        s.blocks.iter().filter(|b| b.1 == 2).count()
    }

    /// Random stable A: a random matrix shifted left so its rightmost eigenvalue is at
    /// −`margin`, and a random positive semidefinite Q = G Gᵀ.
    fn random_stable_system(rng: &mut Rng, n: usize, margin: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let m = random_matrix(rng, n, n) * 2.0;
        let shift = max_real_eig(&m) + margin;
        let a = m - DMatrix::identity(n, n) * shift;
        let g = random_matrix(rng, n, n);
        let q = &g * g.transpose();
        (a, q)
    }

    fn rel_diff(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
        (x - y).norm() / y.norm()
    }

    #[test]
    fn a_one_state_system_matches_the_closed_form() {
        let a = DMatrix::from_element(1, 1, -2.5);
        let q = DMatrix::from_element(1, 1, 3.0);
        let p = solve_continuous_lyapunov(&a, &q).expect("solve");
        assert!((p[(0, 0)] - 3.0 / 5.0).abs() < 1e-15);
        let pd = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
            .expect("doubling");
        assert!((pd[(0, 0)] - 0.6).abs() < 1e-14);
    }

    #[test]
    fn random_stable_systems_of_size_3_9_27_have_tiny_residuals_and_both_solvers_agree() {
        let mut rng = Rng::new(0x5EED_0001);
        let mut pairs_seen = 0;
        for &n in &[3usize, 9, 27] {
            for trial in 0..6 {
                // Margins from comfortable to close to the imaginary axis.
                let margin = [1.0, 0.3, 0.1, 0.05, 0.5, 0.02][trial];
                let (a, q) = random_stable_system(&mut rng, n, margin);
                pairs_seen += complex_pairs(&a);
                let p = solve_continuous_lyapunov(&a, &q).expect("bartels-stewart");
                let res = relative_residual(&a, &p, &q);
                assert!(res < 1e-10, "n={n} trial={trial}: residual {res:e}");
                assert!((&p - p.transpose()).norm() == 0.0);
                let pd = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
                    .expect("doubling");
                let d = rel_diff(&pd, &p);
                assert!(d < 1e-8, "n={n} trial={trial}: methods differ by {d:e}");
            }
        }
        assert!(
            pairs_seen > 10,
            "want complex-eigenvalue (2x2 Schur block) cases"
        );
    }

    /// A badly scaled 27-state system shaped like the seed's (eq. 7.49): a 9-DOF
    /// mass-spring-damper chain with masses 5…1.9e6 and springs 4e4…6e6, driven through its
    /// stiffness by a 9-state block of third-order shaping filters, like the track input.
    fn seed_like_27_state() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let masses = [
            615.0, 1.86e6, 5.12, 3400.0, 40.0, 24000.0, 615.0, 5.12, 40.0,
        ];
        let springs = [
            45200.0, 1.32e6, 6.0e6, 40000.0, 550000.0, 1.32e6, 55000.0, 6.0e6, 45200.0,
        ];
        let nd = 9;
        let mut k = DMatrix::<f64>::zeros(nd, nd);
        for i in 0..nd {
            // Spring i ties mass i to ground, spring i also ties masses i and i+1.
            k[(i, i)] += springs[i];
            if i + 1 < nd {
                let kc = 0.3 * springs[i].min(springs[i + 1]);
                k[(i, i)] += kc;
                k[(i + 1, i + 1)] += kc;
                k[(i, i + 1)] -= kc;
                k[(i + 1, i)] -= kc;
            }
        }
        let m_inv = DMatrix::from_fn(nd, nd, |i, j| if i == j { 1.0 / masses[i] } else { 0.0 });
        let c = &k * 2e-3
            + DMatrix::from_fn(nd, nd, |i, j| if i == j { masses[i] * 0.05 } else { 0.0 });
        let n = 27;
        let mut a = DMatrix::<f64>::zeros(n, n);
        a.view_mut((0, 0), (nd, nd)).copy_from(&(-(&m_inv * &c)));
        a.view_mut((0, nd), (nd, nd)).copy_from(&(-(&m_inv * &k)));
        a.view_mut((nd, 0), (nd, nd))
            .copy_from(&DMatrix::identity(nd, nd));
        // Filter blocks (observable canonical, eq. 3.12 shape) at 17 mph, h = 0.05.
        let (wc, ws, h) = (0.2513 * 17.0, 0.134 * 17.0, 0.05);
        let coeffs = [wc * wc * ws, wc * wc + 2.0 * h * wc * ws, 2.0 * h * wc + ws];
        let mut b = DMatrix::<f64>::zeros(n, 3);
        for ch in 0..3 {
            let o = 18 + 3 * ch;
            a[(o + 1, o)] = 1.0;
            a[(o + 2, o + 1)] = 1.0;
            for (r, cf) in coeffs.iter().enumerate() {
                a[(o + r, o + 2)] = -cf;
            }
            b[(o, ch)] = wc;
            b[(o + 1, ch)] = 1.0;
            // Filter output u_ch = ψ_{o+2} forces wheel-like masses through a rail spring.
            let dof = [4usize, 7, 8][ch];
            a[(dof, o + 2)] = springs[dof] / masses[dof];
        }
        let w = DMatrix::from_fn(3, 3, |i, j| if i == j { [2.9, 2.2, 2.2][i] } else { 0.0 });
        (a, b, w)
    }

    #[test]
    fn a_badly_scaled_seed_like_27_state_system_is_solved_by_both_methods() {
        let (a, b, w) = seed_like_27_state();
        assert!(max_real_eig(&a) < 0.0);
        let q = &b * &w * b.transpose();
        let p = solve_continuous_lyapunov(&a, &q).expect("bartels-stewart");
        let res = relative_residual(&a, &p, &q);
        assert!(res < 1e-10, "residual {res:e}");
        let pd = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
            .expect("doubling");
        let d = rel_diff(&pd, &p);
        assert!(d < 1e-8, "methods differ by {d:e}");
        // Reference: the n²×n² Kronecker system (I ⊗ A + A ⊗ I) vec P = −vec Q.
        let n = 27;
        let eye = DMatrix::<f64>::identity(n, n);
        let kron = eye.kronecker(&a) + a.kronecker(&eye);
        let rhs = DMatrix::from_column_slice(n * n, 1, (-&q).as_slice());
        let x = kron.lu().solve(&rhs).expect("kronecker");
        let pk = DMatrix::from_column_slice(n, n, x.as_slice());
        assert!(rel_diff(&pk, &p) < 1e-8);
        // Entries of states of very different sizes agree relative to √(P_ii P_jj), thanks
        // to the equilibration pass.
        for i in 0..n {
            for j in 0..n {
                let scale = (p[(i, i)] * p[(j, j)]).sqrt();
                let e = (pd[(i, j)] - p[(i, j)]).abs() / scale;
                assert!(e < 1e-8, "entry ({i},{j}): {e:e}");
            }
        }
    }

    #[test]
    fn a_block_with_known_complex_eigenvalues_is_solved_exactly() {
        // A = S diag([-0.1, 3; -3, -0.1], -2, [-1, 0.5; -0.5, -1]) S⁻¹ with a fixed S.
        let mut core = DMatrix::<f64>::zeros(5, 5);
        core[(0, 0)] = -0.1;
        core[(0, 1)] = 3.0;
        core[(1, 0)] = -3.0;
        core[(1, 1)] = -0.1;
        core[(2, 2)] = -2.0;
        core[(3, 3)] = -1.0;
        core[(3, 4)] = 0.5;
        core[(4, 3)] = -0.5;
        core[(4, 4)] = -1.0;
        let mut rng = Rng::new(42);
        let s = DMatrix::identity(5, 5) * 2.0 + random_matrix(&mut rng, 5, 5) * 0.5;
        let s_inv = s.clone().try_inverse().expect("invertible");
        let a = &s * core * s_inv;
        assert_eq!(complex_pairs(&a), 2);
        let q = DMatrix::identity(5, 5);
        let p = solve_continuous_lyapunov(&a, &q).expect("solve");
        assert!(relative_residual(&a, &p, &q) < 1e-12);
        let pd = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
            .expect("doubling");
        assert!(rel_diff(&pd, &p) < 1e-10);
        // P of a stable system with Q > 0 is positive definite.
        assert!(p.clone().cholesky().is_some());
    }

    #[test]
    fn an_unstable_matrix_is_rejected_with_its_largest_real_part() {
        let a = DMatrix::from_row_slice(3, 3, &[0.5, 1.0, 0.0, 0.0, -1.0, 2.0, 0.0, 0.0, -3.0]);
        let q = DMatrix::identity(3, 3);
        match solve_continuous_lyapunov(&a, &q) {
            Err(LyapunovError::Unstable { max_real_part }) => {
                assert!((max_real_part - 0.5).abs() < 1e-12)
            }
            other => panic!("expected Unstable, got {other:?}"),
        }
        assert!(matches!(
            solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default()),
            Err(LyapunovError::Unstable { .. })
        ));
        // A marginally stable oscillator (eigenvalues ±j) is rejected too.
        let osc = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert!(matches!(
            solve_continuous_lyapunov(&osc, &DMatrix::identity(2, 2)),
            Err(LyapunovError::Unstable { .. })
        ));
        assert!(matches!(
            ResponsePsd::new(
                &a,
                &DMatrix::identity(3, 3),
                &DMatrix::identity(3, 3),
                &DMatrix::identity(3, 3)
            ),
            Err(LyapunovError::Unstable { .. })
        ));
    }

    #[test]
    fn bad_shapes_and_non_finite_inputs_are_typed_errors() {
        let a = DMatrix::from_element(2, 3, -1.0);
        assert!(matches!(
            solve_continuous_lyapunov(&a, &DMatrix::identity(2, 2)),
            Err(LyapunovError::NotSquare { what: "A", .. })
        ));
        let a = DMatrix::identity(2, 2) * -1.0;
        assert!(matches!(
            solve_continuous_lyapunov(&a, &DMatrix::identity(3, 3)),
            Err(LyapunovError::DimensionMismatch { what: "Q", .. })
        ));
        let mut q = DMatrix::identity(2, 2);
        q[(0, 1)] = f64::NAN;
        assert!(matches!(
            solve_continuous_lyapunov(&a, &q),
            Err(LyapunovError::NonFinite { what: "Q" })
        ));
        assert!(relative_residual(&a, &DMatrix::identity(3, 3), &q).is_nan());
        let empty = DMatrix::<f64>::zeros(0, 0);
        assert_eq!(
            solve_continuous_lyapunov(&empty, &empty)
                .expect("empty")
                .shape(),
            (0, 0)
        );
    }

    #[test]
    fn doubling_reports_non_convergence_when_given_too_few_iterations() {
        // Lightly damped oscillator: ζ = 0.001 needs ~20 doublings.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -0.002]);
        let q = DMatrix::identity(2, 2);
        let opts = DoublingOptions {
            max_iterations: 5,
            ..DoublingOptions::default()
        };
        assert!(matches!(
            solve_continuous_lyapunov_doubling(&a, &q, &opts),
            Err(LyapunovError::NotConverged { iterations: 5, .. })
        ));
        let p = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
            .expect("converges with the default limit");
        assert!(relative_residual(&a, &p, &q) < 1e-10);
    }

    #[test]
    fn doubling_accepts_an_explicit_shift_and_rejects_a_bad_one() {
        let mut rng = Rng::new(7);
        let (a, q) = random_stable_system(&mut rng, 9, 0.2);
        let p = solve_continuous_lyapunov(&a, &q).expect("bs");
        for shift in [0.3, 3.0] {
            let opts = DoublingOptions {
                shift: Some(shift),
                ..DoublingOptions::default()
            };
            let pd = solve_continuous_lyapunov_doubling(&a, &q, &opts).expect("doubling");
            assert!(rel_diff(&pd, &p) < 1e-8, "shift {shift}");
        }
        for bad in [0.0, -1.0, f64::NAN] {
            let opts = DoublingOptions {
                shift: Some(bad),
                ..DoublingOptions::default()
            };
            assert!(matches!(
                solve_continuous_lyapunov_doubling(&a, &q, &opts),
                Err(LyapunovError::InvalidShift { .. })
            ));
        }
    }

    /// Simpson's rule in u = ln ω over [lo, hi] with `n` (even) panels.
    fn integrate_log(f: impl Fn(f64) -> f64, lo: f64, hi: f64, n: usize) -> f64 {
        let (ul, uh) = (lo.ln(), hi.ln());
        let h = (uh - ul) / n as f64;
        let g = |u: f64| {
            let w = u.exp();
            f(w) * w
        };
        let mut s = g(ul) + g(uh);
        for i in 1..n {
            let u = ul + h * i as f64;
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * g(u);
        }
        s * h / 3.0
    }

    /// Lightly damped 2-DOF oscillator (masses 1 and 0.5, ζ ≈ 1%), two correlated forces.
    fn two_dof() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.5]);
        let k = DMatrix::from_row_slice(2, 2, &[3.0, -1.0, -1.0, 1.0]);
        let c = &m * 0.01 + &k * 0.005;
        let m_inv = m.clone().try_inverse().expect("mass");
        let mut a = DMatrix::zeros(4, 4);
        a.view_mut((0, 2), (2, 2))
            .copy_from(&DMatrix::identity(2, 2));
        a.view_mut((2, 0), (2, 2)).copy_from(&(-(&m_inv * &k)));
        a.view_mut((2, 2), (2, 2)).copy_from(&(-(&m_inv * &c)));
        let mut b = DMatrix::zeros(4, 2);
        b.view_mut((2, 0), (2, 2)).copy_from(&m_inv);
        let mut cm = DMatrix::zeros(2, 4);
        cm.view_mut((0, 0), (2, 2))
            .copy_from(&DMatrix::identity(2, 2));
        let w = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        (a, b, cm, w)
    }

    #[test]
    fn response_psd_of_a_lightly_damped_two_dof_oscillator_integrates_to_the_lyapunov_variance() {
        let (a, b, c, w) = two_dof();
        let p = stationary_covariance(&a, &b, &w).expect("covariance");
        let cov = &c * &p * c.transpose();
        let psd = ResponsePsd::new(&a, &b, &c, &w).expect("psd");
        for r in 0..2 {
            for col in 0..2 {
                let f = |om: f64| {
                    psd.psd_matrix(om)
                        .map(|s| s[(r, col)].re)
                        .unwrap_or(f64::NAN)
                };
                // (1/π) ∫_0^∞: a flat low end below 1e-4 rad/s plus a log grid; the tail
                // beyond 1e4 rad/s (∝ ω⁻⁴) is negligible.
                let integral =
                    (f(1e-4) * 1e-4 + integrate_log(f, 1e-4, 1e4, 40_000)) / std::f64::consts::PI;
                let rel = (integral - cov[(r, col)]).abs() / cov[(r, r)].abs();
                assert!(rel < 1e-2, "({r},{col}): {integral} vs {}", cov[(r, col)]);
                assert!(rel < 1e-5, "({r},{col}) only within {rel:e}");
            }
        }
    }

    #[test]
    fn the_psd_matrix_is_hermitian_and_matches_a_direct_complex_solve() {
        let (a, b, c, w) = two_dof();
        let psd = ResponsePsd::new(&a, &b, &c, &w).expect("psd");
        let n = a.nrows();
        for &om in &[0.0, 0.3, 1.0, 1.9, 7.0] {
            let s = psd.psd_matrix(om).expect("eval");
            assert!((&s - s.adjoint()).norm() < 1e-12 * s.norm());
            // Direct: G = C (jωI − A)⁻¹ B with nalgebra's complex LU.
            let mj = DMatrix::from_fn(n, n, |i, j| {
                Complex::new(-a[(i, j)], if i == j { om } else { 0.0 })
            });
            let bc = b.map(|x| Complex::new(x, 0.0));
            let x = mj.lu().solve(&bc).expect("solve");
            let g = c.map(|x| Complex::new(x, 0.0)) * x;
            let direct = &g * w.map(|x| Complex::new(x, 0.0)) * g.adjoint();
            assert!((&s - &direct).norm() < 1e-10 * direct.norm(), "omega {om}");
            let auto = psd.auto_psd(om).expect("auto");
            for i in 0..2 {
                assert!((auto[i] - direct[(i, i)].re).abs() < 1e-10 * direct[(i, i)].re);
            }
        }
    }

    #[test]
    fn psd_conventions_all_integrate_to_the_same_variance() {
        // First-order filter ẋ = −a x + w, E[w w] = W δ: variance W / 2a.
        let (alpha, w) = (1.7f64, 0.9f64);
        let s = |om: f64| w / (alpha * alpha + om * om); // seed convention
        let var = w / (2.0 * alpha);
        let two_pi = 2.0 * std::f64::consts::PI;
        let conv = |c: PsdConvention| {
            let f = |x: f64| c.scale_from_seed() * s(c.omega_of(x));
            match c {
                // Two-sided conventions: integral over the whole line = 2 × half line.
                PsdConvention::Seed => 2.0 * integrate_log(f, 1e-6, 1e6, 20_000) / two_pi,
                PsdConvention::TwoSidedPerRadS => 2.0 * integrate_log(f, 1e-6, 1e6, 20_000),
                PsdConvention::OneSidedPerRadS => integrate_log(f, 1e-6, 1e6, 20_000),
                PsdConvention::OneSidedPerHz => integrate_log(f, 1e-7, 1e5, 20_000),
            }
        };
        for c in [
            PsdConvention::Seed,
            PsdConvention::TwoSidedPerRadS,
            PsdConvention::OneSidedPerRadS,
            PsdConvention::OneSidedPerHz,
        ] {
            let v = conv(c);
            assert!((v - var).abs() < 1e-5 * var, "{c:?}: {v} vs {var}");
        }
        assert_eq!(PsdConvention::OneSidedPerHz.white_noise_level(w), 2.0 * w);
        assert!((PsdConvention::TwoSidedPerRadS.white_noise_level(w) - w / two_pi).abs() < 1e-16);
    }
}
