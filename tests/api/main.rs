//! Black-box tests of `rockstudy serve`: each test starts the real binary on an
//! ephemeral loopback port with its own temporary database.

mod helpers;

mod auth;
mod cancel;
mod cluster;
mod concurrency;
mod contract;
mod edges;
mod fairness;
mod faults;
mod hygiene;
mod labels;
mod lifecycle;
mod load;
mod malformed;
mod plots;
mod recovery;
mod retention;
mod review;
mod scale;
