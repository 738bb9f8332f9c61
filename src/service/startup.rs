//! Building and running the application: database, recovery, workers, router, and a
//! graceful shutdown on SIGINT/SIGTERM.

use std::io::Write;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{watch, Notify};
use tokio::task::JoinSet;

use crate::service::bus::Bus;
use crate::service::config::{ConfigError, NodeConfig, ServeArgs, Settings, WorkerArgs};
use crate::service::metrics::Metrics;
use crate::service::reads::Reads;
use crate::service::store::{Backend, NodeInfo, Store, StoreError};
use crate::service::worker::{NodeSettings, Running, WorkerContext};
use crate::service::{node, retention, routes, server, telemetry, AppState};

/// Why the service could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("server error: {0}")]
    Serve(#[from] std::io::Error),
}

/// A bound, migrated, recovered service that has not started serving yet.
pub struct Application {
    listener: TcpListener,
    state: AppState,
    shutdown_tx: watch::Sender<bool>,
}

impl Application {
    pub async fn build(settings: Settings) -> Result<Self, StartupError> {
        let store = Store::connect_sized(
            &settings.db,
            pool_size(settings.node.workers + settings.node.quick_slots),
        )
        .await?;
        tracing::info!(db = %settings.database_url, "database open and migrated");
        let metrics = Arc::new(Metrics::new());
        recover(&store, &settings.node, &metrics).await?;
        let role = if settings.node.workers == 0 {
            "api"
        } else {
            "api+worker"
        };
        let info = node::identity(
            settings.node.node_name.as_deref(),
            role,
            settings.node.workers,
        );
        store.register_node(&info).await?;
        let listener =
            TcpListener::bind(settings.addr)
                .await
                .map_err(|source| StartupError::Bind {
                    addr: settings.addr,
                    source,
                })?;
        if !settings.addr.ip().is_loopback() && settings.token.is_none() {
            tracing::warn!(
                addr = %settings.addr,
                "listening on a non-loopback address without a token: anyone who can reach it can submit studies (set ROCKSTUDY_TOKEN or --token-file)"
            );
        }
        let (shutdown_tx, shutdown_rx) = watch::channel(false);
        let reads = Arc::new(Reads::new(
            settings.http.heavy_reads,
            settings.http.read_cache_bytes,
        ));
        let state = AppState {
            store,
            settings: Arc::new(settings),
            running: Arc::new(Running::default()),
            wake: Arc::new(Notify::new()),
            metrics,
            bus: Bus::new(),
            shutdown: shutdown_rx,
            node: Arc::new(info),
            reads,
            streams: Arc::default(),
        };
        Ok(Self {
            listener,
            state,
            shutdown_tx,
        })
    }

    pub fn local_addr(&self) -> Result<SocketAddr, std::io::Error> {
        self.listener.local_addr()
    }

    /// Serve until `signal` resolves, then stop: no new requests, running studies are
    /// interrupted and put back in the queue, open event streams end.
    pub async fn run_until(
        self,
        signal: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), StartupError> {
        let Self {
            listener,
            state,
            shutdown_tx,
        } = self;
        let settings = state.settings.clone();
        let ctx = worker_context(
            &state.store,
            &settings.node,
            &state.node,
            state.running.clone(),
            state.wake.clone(),
            state.metrics.clone(),
            state.bus.clone(),
        );
        let mut workers = JoinSet::new();
        node::spawn(
            &mut workers,
            &ctx,
            settings.node.workers,
            settings.node.quick_slots,
            &state.shutdown,
        );
        workers.spawn(retention::run(
            state.store.clone(),
            settings.retention.clone(),
            state.metrics.clone(),
            state.shutdown.clone(),
        ));
        let store = state.store.clone();
        let app = routes::router(state);
        let addr = listener.local_addr()?;
        tracing::info!(%addr, workers = settings.node.workers,
            quick_slots = settings.node.quick_slots, auth = settings.token.is_some(),
            "rockstudy serve listening");
        // The line tests and scripts wait for (stdout, flushed).
        println!("rockstudy listening on http://{addr}");
        let _ = std::io::stdout().flush();

        let tx = shutdown_tx.clone();
        let served = server::serve(listener, app, settings.http.clone(), async move {
            signal.await;
            tracing::info!("shutting down");
            let _ = tx.send(true);
        })
        .await;
        let _ = shutdown_tx.send(true);
        // Workers stop their studies within a progress interval; give them a bound.
        let drain = async { while workers.join_next().await.is_some() {} };
        if tokio::time::timeout(Duration::from_secs(10), drain)
            .await
            .is_err()
        {
            tracing::warn!("workers did not stop in time; their studies will be rerun");
        }
        store.close().await;
        tracing::info!("stopped");
        served.map_err(StartupError::Serve)
    }
}

/// PostgreSQL connections of a node: a coordinator and a compute slot per worker, each
/// with about one query in flight, the heartbeat, and room for HTTP handlers.
fn pool_size(workers: usize) -> u32 {
    u32::try_from(2 * workers + 8).unwrap_or(u32::MAX)
}

/// What a node's coordinators and compute slots share.
fn worker_context(
    store: &Store,
    cfg: &NodeConfig,
    info: &NodeInfo,
    running: Arc<Running>,
    wake: Arc<Notify>,
    metrics: Arc<Metrics>,
    bus: Bus,
) -> WorkerContext {
    WorkerContext {
        store: store.clone(),
        running,
        wake,
        chunks_planned: Arc::new(Notify::new()),
        chunk_finished: Arc::new(Notify::new()),
        specs: Arc::default(),
        metrics,
        bus,
        quick_pool: quick_pool(cfg.quick_slots),
        node: NodeSettings {
            id: info.id.as_str().into(),
            lease: cfg.lease,
            max_attempts: cfg.max_attempts,
            time_limit: cfg.time_limit,
            result_limit_bytes: cfg.result_limit_bytes,
            chunk_size: cfg.chunk_size,
        },
    }
}

/// The quick lane's threads (one per quick slot), apart from the global rayon pool.
fn quick_pool(slots: usize) -> Option<Arc<rayon::ThreadPool>> {
    if slots == 0 {
        return None;
    }
    match rayon::ThreadPoolBuilder::new()
        .num_threads(slots)
        .thread_name(|i| format!("rockstudy-quick-{i}"))
        .build()
    {
        Ok(p) => Some(Arc::new(p)),
        Err(e) => {
            tracing::warn!(error = %e, "cannot start the quick lane's threads; it shares the global pool");
            None
        }
    }
}

/// Release what a previous process left running — on SQLite only, where one server owns
/// the file. On PostgreSQL other nodes may be alive: a dead node's work is taken over when
/// its leases expire.
async fn recover(store: &Store, cfg: &NodeConfig, metrics: &Metrics) -> Result<(), StoreError> {
    if store.backend() != Backend::Sqlite {
        return Ok(());
    }
    let (requeued, failed) = store.recover(cfg.max_attempts).await?;
    if requeued + failed > 0 {
        tracing::warn!(
            requeued,
            failed,
            "recovered studies left running by a previous process"
        );
    }
    metrics.record_requeued(requeued);
    Ok(())
}

/// `rockstudy worker`: a node that claims and runs work from the shared database until
/// SIGINT/SIGTERM, without serving HTTP.
pub async fn worker(args: WorkerArgs) -> Result<(), StartupError> {
    telemetry::init();
    let cfg = NodeConfig::resolve(&args.db, &args.node, false)?;
    run_worker_until(cfg, shutdown_signal()).await
}

/// Run a worker node until `signal` resolves; running work is interrupted and put back.
pub async fn run_worker_until(
    cfg: NodeConfig,
    signal: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), StartupError> {
    let store = Store::connect_sized(&cfg.db, pool_size(cfg.workers + cfg.quick_slots)).await?;
    let info = node::identity(cfg.node_name.as_deref(), "worker", cfg.workers);
    store.register_node(&info).await?;
    tracing::info!(node = %info.id, name = %info.name, slots = cfg.workers,
        db = %crate::service::config::database_url(&cfg.db), "rockstudy worker started");
    // The line tests and scripts wait for (stdout, flushed).
    println!("rockstudy worker {} running {} slots", info.id, cfg.workers);
    let _ = std::io::stdout().flush();
    let ctx = worker_context(
        &store,
        &cfg,
        &info,
        Arc::new(Running::default()),
        Arc::new(Notify::new()),
        Arc::new(Metrics::new()),
        Bus::new(),
    );
    let (tx, rx) = watch::channel(false);
    let mut workers = JoinSet::new();
    node::spawn(&mut workers, &ctx, cfg.workers, cfg.quick_slots, &rx);
    signal.await;
    tracing::info!("shutting down");
    let _ = tx.send(true);
    let drain = async { while workers.join_next().await.is_some() {} };
    if tokio::time::timeout(Duration::from_secs(10), drain)
        .await
        .is_err()
    {
        tracing::warn!("work did not stop in time; its leases will expire and it will be rerun");
    }
    store.close().await;
    tracing::info!("stopped");
    Ok(())
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for SIGINT");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = terminate => {}
    }
}

/// `rockstudy serve`: resolve settings, build, and serve until SIGINT/SIGTERM.
pub async fn serve(args: ServeArgs) -> Result<(), StartupError> {
    telemetry::init();
    let settings = Settings::from_args(args)?;
    let app = Application::build(settings).await?;
    app.run_until(shutdown_signal()).await
}
