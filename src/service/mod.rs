//! The HTTP batch-study service (`rockstudy serve`, `rockstudy worker`): an axum API over
//! a durable queue (embedded SQLite, or PostgreSQL shared by many nodes), coordinators
//! that fan studies out into chunks, compute slots that run chunks off the async runtime
//! under heartbeated leases, problem+json errors, optional bearer-token auth, Prometheus
//! metrics and an OpenAPI contract.

pub mod auth;
pub mod bus;
pub mod config;
pub mod coordinator;
pub mod dashboard;
pub mod downloads;
pub mod healthcheck;
pub mod lookup;
pub mod meta;
pub mod metrics;
pub mod node;
pub mod openapi;
pub mod plots;
pub mod problem;
pub mod reads;
pub mod retention;
pub mod routes;
pub mod server;
pub mod startup;
pub mod store;
pub mod telemetry;
pub mod worker;

use std::sync::Arc;

use tokio::sync::{watch, Notify};

pub use config::{ServeArgs, Settings, WorkerArgs};
pub use startup::{serve, worker, Application};

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub store: store::Store,
    pub settings: Arc<Settings>,
    pub running: Arc<worker::Running>,
    pub wake: Arc<Notify>,
    pub metrics: Arc<metrics::Metrics>,
    pub bus: bus::Bus,
    pub shutdown: watch::Receiver<bool>,
    /// This process in the node registry.
    pub node: Arc<store::NodeInfo>,
    /// Heavy reads (results, CSV, plots): the gate and the cache.
    pub reads: Arc<reads::Reads>,
    /// Open event streams per client.
    pub streams: Arc<routes::events::ClientStreams>,
}
