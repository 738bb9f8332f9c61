//! rockstudy: the HTTP batch-study service over [`rockstudy_core`] (the models and studies,
//! re-exported here so `rockstudy::params`, `rockstudy::study`, … keep their paths). The
//! service layer owns threads, tokio, SQL and time; the core below it is pure.

pub use rockstudy_core::*;

#[cfg(test)]
mod hygiene;
pub mod service;
