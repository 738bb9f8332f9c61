//! What can go wrong in a solve or a PSD evaluation, and the input checks that say so.

use std::fmt;

use nalgebra::DMatrix;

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

pub(super) fn check_square(m: &DMatrix<f64>, what: &'static str) -> Result<usize, LyapunovError> {
    if m.nrows() != m.ncols() {
        return Err(LyapunovError::NotSquare {
            what,
            rows: m.nrows(),
            cols: m.ncols(),
        });
    }
    Ok(m.nrows())
}

pub(super) fn check_shape(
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

pub(super) fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), LyapunovError> {
    if m.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LyapunovError::NonFinite { what })
    }
}

pub(super) fn symmetric_part(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}
