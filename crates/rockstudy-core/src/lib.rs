// Index loops mirror the matrix algebra of the seed (q̈ = P f, row by row); iterator
// chains would hide it. NaN-aware comparisons (`!(err <= 1.0)`) are deliberate.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

//! rockstudy-core: freight-car rock-and-roll on jointed track — the seed thesis'
//! multiconfiguration and single configuration models, their integrators, measures and
//! studies. Pure and deterministic (`params` → `mcm`/`scm` → `integrate` → `simulate` →
//! `study`): no I/O, no global state, seeded randomness; threads, SQL and time belong to the
//! service crate (`rockstudy`).

pub mod config;
pub mod error;
pub mod integrate;
pub mod linearize;
pub mod lyapunov;
pub mod mcm;
pub mod minimax;
pub mod model;
pub mod params;
pub mod periodic;
pub mod rng;
pub mod scm;
pub mod simulate;
pub mod spec;
pub mod stick_slip;
pub mod study;
pub mod track;
pub mod track_psd;
pub mod uq;

pub use error::{FieldError, SpecError, StudyError};
pub use study::{StudySpec, ValidSpec};
