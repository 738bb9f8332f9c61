//! Bartels–Stewart on the real Schur form (eq. 7.56): balancing, the block back-substitution
//! over the quasi-triangular factor, and the diagonal equilibration pass.

use nalgebra::DMatrix;

use super::error::{check_finite, check_shape, check_square, symmetric_part, LyapunovError};
use super::schur::RealSchur;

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
/// [`stationary_covariance`](super::stationary_covariance)).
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
