//! Settings of `rockstudy serve` and `rockstudy worker`: command-line flags, each with an
//! environment variable.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::service::store::Backend;

/// Flags of `rockstudy serve`.
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on: IP:PORT or HOST:PORT (a host name is resolved at start, its
    /// first IPv4 address preferred); port 0 picks a free port (the bound address is
    /// printed).
    #[arg(
        long,
        env = "ROCKSTUDY_ADDR",
        default_value = "127.0.0.1:8080",
        value_name = "HOST:PORT"
    )]
    pub addr: String,
    /// Database: a SQLite file (created and migrated at start), a `sqlite://` URL, or a
    /// `postgres://` URL shared by many nodes.
    #[arg(long, env = "ROCKSTUDY_DB", default_value = "./rockstudy.db")]
    pub db: String,
    /// Most queued studies; further submissions get 429 with Retry-After.
    #[arg(long, env = "ROCKSTUDY_QUEUE_LIMIT", default_value_t = 10_000)]
    pub queue_limit: u64,
    /// Largest accepted request body [bytes].
    #[arg(long, env = "ROCKSTUDY_BODY_LIMIT_BYTES", default_value_t = 1_048_576)]
    pub body_limit_bytes: usize,
    /// Most simulations one study may need (`total` of its progress).
    #[arg(long, env = "ROCKSTUDY_MAX_SIMULATIONS", default_value_t = 200_000)]
    pub max_simulations: u64,
    /// File holding the bearer token (overrides ROCKSTUDY_TOKEN).
    #[arg(long, env = "ROCKSTUDY_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Browser origins allowed to call the API (CORS), e.g. a dashboard's
    /// `https://review.example.com`; repeat or separate with commas. None = no CORS.
    #[arg(
        long = "cors-origin",
        env = "ROCKSTUDY_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    #[command(flatten)]
    pub http: HttpArgs,
    #[command(flatten)]
    pub retention: RetentionArgs,
    #[command(flatten)]
    pub node: NodeArgs,
}

/// Connection hygiene and read limits of `rockstudy serve`.
#[derive(Debug, Clone, Args)]
pub struct HttpArgs {
    /// Seconds a client has to send a request's complete head (request line and
    /// headers) once its first byte arrived; slower connections are closed.
    #[arg(long, env = "ROCKSTUDY_HEADER_TIMEOUT_S", default_value_t = 10.0)]
    pub header_timeout_s: f64,
    /// Seconds a connection may stay open with no request in progress and no traffic
    /// (idle keep-alive, or a new connection that sends nothing) before it is closed.
    #[arg(long, env = "ROCKSTUDY_KEEP_ALIVE_S", default_value_t = 30.0)]
    pub keep_alive_s: f64,
    /// Seconds a client has to send a whole request body; 408 past it.
    #[arg(long, env = "ROCKSTUDY_BODY_TIMEOUT_S", default_value_t = 30.0)]
    pub body_timeout_s: f64,
    /// Most connections open at once (lowered to fit the open-file limit). At the limit
    /// a new connection closes the oldest one that has no request in progress; when
    /// every connection is busy it is answered 503.
    #[arg(long, env = "ROCKSTUDY_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// Most event streams (`/events`) one client address may hold open; 429 past it.
    #[arg(long, env = "ROCKSTUDY_MAX_STREAMS_PER_CLIENT", default_value_t = 32)]
    pub max_streams_per_client: usize,
    /// Results, CSV tables and plots read and decoded at the same time (further reads
    /// wait their turn); bounds the memory large results take.
    #[arg(long, env = "ROCKSTUDY_HEAVY_READS", default_value_t = 2)]
    pub heavy_reads: usize,
    /// Bytes of rendered plots and decoded tables kept in memory for repeated reads.
    #[arg(long, env = "ROCKSTUDY_READ_CACHE_BYTES", default_value_t = 96 * 1_048_576)]
    pub read_cache_bytes: usize,
}

/// Retention of ended studies (`rockstudy serve`).
#[derive(Debug, Clone, Args)]
pub struct RetentionArgs {
    /// Delete studies that ended more than this many days ago (with their results and
    /// chunks); 0 keeps them forever.
    #[arg(long, env = "ROCKSTUDY_RETAIN_DAYS", default_value_t = 365.0)]
    pub retain_days: f64,
    /// Delete the oldest ended studies while the database keeps more than this many
    /// bytes of specs, results and chunks; 0 = no limit.
    #[arg(long, env = "ROCKSTUDY_RETAIN_BYTES", default_value_t = 10 * (1u64 << 30))]
    pub retain_bytes: u64,
    /// Seconds between retention passes (one also runs at start).
    #[arg(long, env = "ROCKSTUDY_RETAIN_CHECK_S", default_value_t = 600.0)]
    pub retain_check_s: f64,
}

/// Flags of `rockstudy worker`: a node that runs studies without serving HTTP.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// The shared PostgreSQL database (`postgres://…`).
    #[arg(long, env = "ROCKSTUDY_DB")]
    pub db: String,
    #[command(flatten)]
    pub node: NodeArgs,
}

/// How a node runs work (both roles).
#[derive(Debug, Clone, Args)]
pub struct NodeArgs {
    /// Compute slots: chunks run at the same time, and as many studies coordinated
    /// (default: available cores). `serve --workers 0` is a pure API node.
    #[arg(long, env = "ROCKSTUDY_WORKERS")]
    pub workers: Option<usize>,
    /// Quick-lane slots (each one compute slot and one coordinator more) that take only
    /// studies of at most 64 simulations, so a quick study never waits behind long ones;
    /// a study that outlasts the lane's budget moves to the normal slots. 0 = none.
    #[arg(long, env = "ROCKSTUDY_QUICK_SLOTS", default_value_t = 1)]
    pub quick_slots: usize,
    /// Wall-clock limit of one study [s]; a study past it fails with "time limit".
    #[arg(long, env = "ROCKSTUDY_TIME_LIMIT_S", default_value_t = 3600.0)]
    pub time_limit_s: f64,
    /// Largest stored result document [bytes]; a larger result fails the study.
    #[arg(long, env = "ROCKSTUDY_RESULT_LIMIT_BYTES", default_value_t = 64 * 1_048_576)]
    pub result_limit_bytes: usize,
    /// Runs of one study or chunk (first run and reruns after a node died) before it fails.
    #[arg(long, env = "ROCKSTUDY_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// Lease of claimed work [s]: renewed four times a second while the work runs; when a
    /// node stops renewing, another node takes the work over this long after.
    #[arg(long, env = "ROCKSTUDY_LEASE_S", default_value_t = 30.0)]
    pub lease_s: f64,
    /// Simulations per chunk when a study is fanned out.
    #[arg(long, env = "ROCKSTUDY_CHUNK_SIZE", default_value_t = 32)]
    pub chunk_size: u64,
    /// Name shown in GET /v1/nodes (default: host:pid).
    #[arg(long, env = "ROCKSTUDY_NODE_NAME")]
    pub node_name: Option<String>,
}

/// Resolved node settings.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    pub db: String,
    pub backend: Backend,
    pub workers: usize,
    /// Quick-lane slots (0 on an API-only node).
    pub quick_slots: usize,
    pub time_limit: Duration,
    pub result_limit_bytes: usize,
    pub max_attempts: u32,
    pub lease: Duration,
    pub chunk_size: u64,
    pub node_name: Option<String>,
}

impl NodeConfig {
    /// Check the node flags for database `db`; `api` tells whether the node serves HTTP
    /// (only an API node may have no compute slots).
    pub fn resolve(db: &str, args: &NodeArgs, api: bool) -> Result<Self, ConfigError> {
        let backend = Backend::of(db);
        let workers = args
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if workers == 0 && !api {
            return Err(ConfigError::Invalid(
                "--workers must be at least 1 for a worker node".into(),
            ));
        }
        if workers == 0 && backend == Backend::Sqlite {
            return Err(ConfigError::Invalid(
                "--workers 0 (a pure API node) needs a PostgreSQL --db shared with \
                 `rockstudy worker` nodes; with SQLite give at least 1"
                    .into(),
            ));
        }
        if !api && backend == Backend::Sqlite {
            return Err(ConfigError::Invalid(format!(
                "--db: `rockstudy worker` needs a shared PostgreSQL database \
                 (postgres://…), got `{db}`; with SQLite run `rockstudy serve`, which has its own workers"
            )));
        }
        if !(args.time_limit_s.is_finite() && args.time_limit_s > 0.0) {
            return Err(ConfigError::Invalid(
                "--time-limit-s must be a positive number".into(),
            ));
        }
        if args.max_attempts == 0 {
            return Err(ConfigError::Invalid(
                "--max-attempts must be at least 1".into(),
            ));
        }
        // At least four renewals (every 250 ms) fit in a lease.
        if !(args.lease_s.is_finite() && (1.0..=3600.0).contains(&args.lease_s)) {
            return Err(ConfigError::Invalid(
                "--lease-s must be between 1 and 3600".into(),
            ));
        }
        if args.quick_slots > 64 {
            return Err(ConfigError::Invalid(
                "--quick-slots must be between 0 and 64".into(),
            ));
        }
        if !(1..=100_000).contains(&args.chunk_size) {
            return Err(ConfigError::Invalid(
                "--chunk-size must be between 1 and 100000".into(),
            ));
        }
        Ok(Self {
            db: db.to_string(),
            backend,
            workers,
            quick_slots: if workers == 0 { 0 } else { args.quick_slots },
            time_limit: Duration::from_secs_f64(args.time_limit_s),
            result_limit_bytes: args.result_limit_bytes,
            max_attempts: args.max_attempts,
            lease: Duration::from_secs_f64(args.lease_s),
            chunk_size: args.chunk_size,
            node_name: args.node_name.clone().filter(|n| !n.trim().is_empty()),
        })
    }
}

/// Why the settings cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read token file {path}: {source}")]
    TokenFile {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("token file {0} is empty")]
    EmptyToken(PathBuf),
    #[error("{0}")]
    Invalid(String),
}

/// A secret whose `Debug` output is redacted.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(String);

impl Secret {
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(***)")
    }
}

/// Resolved connection and read limits.
#[derive(Debug, Clone)]
pub struct HttpLimits {
    pub header_timeout: Duration,
    pub keep_alive: Duration,
    pub body_timeout: Duration,
    pub max_connections: usize,
    pub max_streams_per_client: usize,
    pub heavy_reads: usize,
    pub read_cache_bytes: usize,
}

/// Resolved retention (`None` = rule off).
#[derive(Debug, Clone)]
pub struct Retention {
    pub max_age: Option<Duration>,
    pub max_bytes: Option<u64>,
    pub every: Duration,
}

/// Resolved settings of `serve`.
#[derive(Debug, Clone)]
pub struct Settings {
    pub addr: SocketAddr,
    /// `--db` as given: a file path, a `sqlite:` URL or a `postgres://` URL.
    pub db: String,
    /// The same as a URL, without a password (for logs).
    pub database_url: String,
    pub queue_limit: u64,
    pub body_limit_bytes: usize,
    pub max_simulations: u64,
    /// How this node runs work (slots, lease, attempts, limits).
    pub node: NodeConfig,
    /// Bearer token required on protected routes; `None` = no authentication.
    pub token: Option<Secret>,
    pub cors_origins: Vec<axum::http::HeaderValue>,
    pub http: HttpLimits,
    pub retention: Retention,
}

impl Settings {
    /// Resolve flags and environment (`ROCKSTUDY_TOKEN` when no token file is given).
    pub fn from_args(args: ServeArgs) -> Result<Self, ConfigError> {
        let env_token = std::env::var("ROCKSTUDY_TOKEN").ok();
        Self::resolve(args, env_token)
    }

    fn resolve(args: ServeArgs, env_token: Option<String>) -> Result<Self, ConfigError> {
        let token = match &args.token_file {
            Some(path) => {
                let text =
                    std::fs::read_to_string(path).map_err(|source| ConfigError::TokenFile {
                        path: path.clone(),
                        source,
                    })?;
                let t = text.trim().to_string();
                if t.is_empty() {
                    return Err(ConfigError::EmptyToken(path.clone()));
                }
                Some(t)
            }
            None => env_token
                .map(|t| t.trim().to_string())
                .filter(|t| !t.is_empty()),
        };
        let node = NodeConfig::resolve(&args.db, &args.node, true)?;
        let cors_origins = args
            .cors_origins
            .iter()
            .map(|o| o.trim())
            .filter(|o| !o.is_empty())
            .map(|o| {
                axum::http::HeaderValue::from_str(o).map_err(|_| {
                    ConfigError::Invalid(format!("--cors-origin: invalid origin `{o}`"))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let http = HttpLimits::resolve(&args.http)?;
        let retention = Retention::resolve(&args.retention)?;
        Ok(Self {
            cors_origins,
            http,
            retention,
            addr: resolve_addr(&args.addr)?,
            database_url: database_url(&args.db),
            db: args.db,
            queue_limit: args.queue_limit,
            body_limit_bytes: args.body_limit_bytes,
            max_simulations: args.max_simulations,
            node,
            token: token.map(Secret),
        })
    }
}

/// A positive, finite number of seconds named by `flag`.
fn seconds(flag: &str, s: f64, max: f64) -> Result<Duration, ConfigError> {
    if s.is_finite() && s > 0.0 && s <= max {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(ConfigError::Invalid(format!(
            "{flag} must be a number of seconds > 0 and <= {max}, got {s}"
        )))
    }
}

impl HttpLimits {
    fn resolve(a: &HttpArgs) -> Result<Self, ConfigError> {
        let positive = |flag: &str, n: usize| {
            if n == 0 {
                Err(ConfigError::Invalid(format!("{flag} must be at least 1")))
            } else {
                Ok(n)
            }
        };
        Ok(Self {
            header_timeout: seconds("--header-timeout-s", a.header_timeout_s, 3600.0)?,
            keep_alive: seconds("--keep-alive-s", a.keep_alive_s, 86_400.0)?,
            body_timeout: seconds("--body-timeout-s", a.body_timeout_s, 3600.0)?,
            max_connections: positive("--max-connections", a.max_connections)?,
            max_streams_per_client: positive("--max-streams-per-client", a.max_streams_per_client)?,
            heavy_reads: positive("--heavy-reads", a.heavy_reads)?,
            read_cache_bytes: a.read_cache_bytes,
        })
    }
}

impl Retention {
    fn resolve(a: &RetentionArgs) -> Result<Self, ConfigError> {
        if !(a.retain_days.is_finite() && a.retain_days >= 0.0 && a.retain_days <= 36_500.0) {
            return Err(ConfigError::Invalid(format!(
                "--retain-days must be between 0 (keep forever) and 36500, got {}",
                a.retain_days
            )));
        }
        Ok(Self {
            max_age: (a.retain_days > 0.0)
                .then(|| Duration::from_secs_f64(a.retain_days * 86_400.0)),
            max_bytes: (a.retain_bytes > 0).then_some(a.retain_bytes),
            every: seconds("--retain-check-s", a.retain_check_s, 86_400.0)?,
        })
    }
}

/// `--addr`: `IP:PORT`, or `HOST:PORT` resolved now (its first IPv4 address preferred,
/// as clients of `localhost` usually try 127.0.0.1 first).
pub fn resolve_addr(addr: &str) -> Result<SocketAddr, ConfigError> {
    use std::net::ToSocketAddrs;
    if let Ok(a) = addr.parse::<SocketAddr>() {
        return Ok(a);
    }
    let bad = |why: String| {
        ConfigError::Invalid(format!(
            "--addr must be IP:PORT or HOST:PORT (e.g. 127.0.0.1:8080, localhost:8080), \
             got `{addr}`: {why}"
        ))
    };
    let all: Vec<SocketAddr> = addr
        .to_socket_addrs()
        .map_err(|e| bad(e.to_string()))?
        .collect();
    all.iter()
        .find(|a| a.is_ipv4())
        .or(all.first())
        .copied()
        .ok_or_else(|| bad("the host name has no address".into()))
}

/// `./rockstudy.db` → `sqlite://./rockstudy.db?mode=rwc`; URLs pass through, with a
/// PostgreSQL password masked.
pub fn database_url(db: &str) -> String {
    match Backend::of(db) {
        Backend::Postgres => mask_password(db),
        Backend::Sqlite if db.starts_with("sqlite:") => db.to_string(),
        Backend::Sqlite => format!("sqlite://{db}?mode=rwc"),
    }
}

/// `postgres://u:secret@h/db` → `postgres://u:***@h/db`.
fn mask_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let Some((userinfo, host)) = rest.split_once('@') else {
        return url.to_string();
    };
    match userinfo.split_once(':') {
        Some((user, _)) => format!("{scheme}://{user}:***@{host}"),
        None => url.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        serve: ServeArgs,
    }

    #[test]
    fn a_path_becomes_a_create_mode_url() {
        assert_eq!(database_url("/data/r.db"), "sqlite:///data/r.db?mode=rwc");
        assert_eq!(database_url("sqlite::memory:"), "sqlite::memory:");
        assert_eq!(
            database_url("postgres://u:pw@db:5432/r"),
            "postgres://u:***@db:5432/r"
        );
    }

    #[test]
    fn an_api_only_node_needs_postgres_and_a_worker_needs_slots() {
        let cli = Cli::parse_from(["x", "--workers", "0"]);
        let e = Settings::resolve(cli.serve, None).unwrap_err().to_string();
        assert!(e.contains("PostgreSQL"), "{e}");
        let cli = Cli::parse_from(["x", "--workers", "0", "--db", "postgres://h/d"]);
        let s = Settings::resolve(cli.serve, None).unwrap();
        assert_eq!((s.node.workers, s.node.backend), (0, Backend::Postgres));
        let cli = Cli::parse_from(["x", "--workers", "0"]);
        let e = NodeConfig::resolve("postgres://h/d", &cli.serve.node, false).unwrap_err();
        assert!(e.to_string().contains("at least 1"), "{e}");
        let cli = Cli::parse_from(["x", "--workers", "1"]);
        let e = NodeConfig::resolve("r.db", &cli.serve.node, false).unwrap_err();
        assert!(e.to_string().contains("PostgreSQL"), "{e}");
        let cli = Cli::parse_from(["x", "--lease-s", "0.9"]);
        assert!(Settings::resolve(cli.serve, None).is_err());
    }

    #[test]
    fn host_names_resolve_and_bad_addresses_name_the_flag() {
        assert_eq!(
            resolve_addr("localhost:8080").unwrap().to_string(),
            "127.0.0.1:8080"
        );
        assert_eq!(resolve_addr("[::1]:9").unwrap().to_string(), "[::1]:9");
        let e = resolve_addr("localhost").unwrap_err().to_string();
        assert!(e.contains("--addr") && e.contains("HOST:PORT"), "{e}");
        let cli = Cli::parse_from(["x", "--keep-alive-s", "0"]);
        let e = Settings::resolve(cli.serve, None).unwrap_err().to_string();
        assert!(e.contains("--keep-alive-s"), "{e}");
        let cli = Cli::parse_from(["x", "--retain-days", "0", "--retain-bytes", "0"]);
        let s = Settings::resolve(cli.serve, None).unwrap();
        assert!(s.retention.max_age.is_none() && s.retention.max_bytes.is_none());
    }

    #[test]
    fn defaults_resolve() {
        let cli = Cli::parse_from(["x"]);
        let s = Settings::resolve(cli.serve, None).unwrap();
        assert_eq!(s.addr.to_string(), "127.0.0.1:8080");
        assert!(s.node.workers >= 1);
        assert_eq!(s.node.quick_slots, 1);
        assert!(s.token.is_none());
        assert_eq!(s.retention.max_age, Some(Duration::from_secs(365 * 86_400)));
        assert_eq!(s.http.header_timeout, Duration::from_secs(10));
    }

    #[test]
    fn an_env_token_is_trimmed_and_empty_means_none() {
        let cli = Cli::parse_from(["x"]);
        let s = Settings::resolve(cli.serve.clone(), Some(" abc \n".into())).unwrap();
        assert_eq!(s.token.as_ref().map(Secret::expose), Some("abc"));
        assert!(!format!("{s:?}").contains("abc"));
        let s = Settings::resolve(cli.serve, Some("  ".into())).unwrap();
        assert!(s.token.is_none());
    }
}
