//! The real Schur form shared by both solvers and the response PSD: one orthogonal
//! reduction, its 1×1/2×2 diagonal blocks, and the stability check read off them.

use nalgebra::{DMatrix, Schur};

use super::error::LyapunovError;

/// Real Schur form A = U T Uᵀ with T upper quasi-triangular, and the diagonal blocks of T as
/// (first index, size) with size 1 or 2.
pub(super) struct RealSchur {
    pub(super) u: DMatrix<f64>,
    pub(super) t: DMatrix<f64>,
    pub(super) blocks: Vec<(usize, usize)>,
}

impl RealSchur {
    pub(super) fn new(a: &DMatrix<f64>) -> Result<Self, LyapunovError> {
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
    pub(super) fn max_real_part(&self) -> f64 {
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

    pub(super) fn check_stable(&self) -> Result<(), LyapunovError> {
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
