//! Uncertainty quantification for fleets of cars: parameter distributions and their copula
//! ([`dist`]), space-filling designs in the unit cube ([`design`]), the estimators the
//! `fleet` and `sobol` studies report ([`stats`]) and subset simulation for small
//! exceedance probabilities ([`rare`]). Pure and seeded.

pub mod design;
pub mod dist;
pub mod rare;
pub mod stats;

pub use dist::{Correlation, Distribution, Marginal};
