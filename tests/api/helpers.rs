//! Spawns the real `rockstudy serve` binary on an ephemeral loopback port with a temporary
//! database, and offers a small client.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::Value;
use tempfile::TempDir;

/// A quick spec (~1 ms).
pub fn quick_spec() -> Value {
    serde_json::json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":2})
}

/// A sweep that takes several seconds.
pub fn long_spec() -> Value {
    serde_json::json!({"kind":"sweep","model":"scm","speeds_mph":{"from":8,"to":25,"step":0.05},"duration_s":30})
}

#[derive(Debug, Clone, Default)]
pub struct Options {
    pub token: Option<String>,
    pub workers: Option<usize>,
    pub extra: Vec<String>,
    /// Reuse this data directory (restart tests).
    pub dir: Option<Arc<TempDir>>,
    /// A database URL (PostgreSQL) instead of the SQLite file in `dir`.
    pub db: Option<String>,
}

pub struct TestServer {
    child: Child,
    pub base: String,
    pub client: reqwest::Client,
    pub dir: Arc<TempDir>,
    pub token: Option<String>,
}

impl TestServer {
    pub async fn spawn() -> Self {
        Self::spawn_with(Options::default()).await
    }

    pub async fn spawn_with(opts: Options) -> Self {
        let dir = opts
            .dir
            .clone()
            .unwrap_or_else(|| Arc::new(tempfile::tempdir().expect("tempdir")));
        let db = dir.path().join("rockstudy.db");
        let db_arg = opts.db.clone().unwrap_or_else(|| db.display().to_string());
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.path().join("server.log"))
            .expect("log file");
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_rockstudy"));
        cmd.arg("serve")
            .arg("--addr")
            .arg("127.0.0.1:0")
            .arg("--db")
            .arg(&db_arg)
            .arg("--workers")
            .arg(opts.workers.unwrap_or(2).to_string())
            .args(&opts.extra)
            .env_remove("ROCKSTUDY_TOKEN")
            .env_remove("ROCKSTUDY_TOKEN_FILE")
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log));
        if let Some(t) = &opts.token {
            cmd.env("ROCKSTUDY_TOKEN", t);
        }
        let mut child = cmd.spawn().expect("spawn rockstudy serve");
        let base = start_line(&mut child, "rockstudy listening on ")
            .await
            .unwrap_or_else(|| {
                panic!(
                    "server did not start; log:\n{}",
                    read_log(&dir_path_log(&db))
                )
            });
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs(30))
            .build()
            .expect("client");
        let server = TestServer {
            child,
            base,
            client,
            dir,
            token: opts.token,
        };
        server.wait_ready().await;
        server
    }

    async fn wait_ready(&self) {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Ok(r) = self.client.get(self.url("/readyz")).send().await {
                if r.status() == 200 {
                    return;
                }
            }
            assert!(Instant::now() < deadline, "server never became ready");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// A request builder carrying the token, if the server has one.
    pub fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let b = self.client.request(method, self.url(path));
        match &self.token {
            Some(t) => b.bearer_auth(t),
            None => b,
        }
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.req(reqwest::Method::GET, path)
            .send()
            .await
            .expect("GET")
    }

    pub async fn get_json(&self, path: &str) -> Value {
        let r = self.get(path).await;
        assert_eq!(r.status(), 200, "GET {path}");
        r.json().await.expect("json")
    }

    pub async fn submit(&self, spec: &Value) -> reqwest::Response {
        self.req(reqwest::Method::POST, "/v1/studies")
            .json(spec)
            .send()
            .await
            .expect("POST")
    }

    /// Submit and return the id (asserting 202).
    pub async fn submit_ok(&self, spec: &Value) -> String {
        let r = self.submit(spec).await;
        let status = r.status();
        let body: Value = r.json().await.expect("json");
        assert_eq!(status, 202, "{body}");
        body["id"].as_str().expect("id").to_string()
    }

    pub async fn study(&self, id: &str) -> Value {
        self.get_json(&format!("/v1/studies/{id}")).await
    }

    /// Poll until the study is terminal.
    pub async fn wait_terminal(&self, id: &str, timeout: Duration) -> Value {
        self.wait_for(id, timeout, |s| {
            matches!(
                s["status"].as_str(),
                Some("succeeded" | "failed" | "cancelled")
            )
        })
        .await
    }

    pub async fn wait_for(
        &self,
        id: &str,
        timeout: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let s = self.study(id).await;
            if pred(&s) {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "study {id} not there after {timeout:?}: {s}\nlog:\n{}",
                self.log()
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn log(&self) -> String {
        read_log(&self.dir.path().join("server.log"))
    }

    /// SIGKILL the server (no graceful shutdown).
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait for the exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        sigterm(&mut self.child, "server")
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A `rockstudy worker` process on a shared database; killed on drop.
pub struct WorkerProc {
    child: Child,
    /// The node id it announced.
    pub id: String,
    log: PathBuf,
}

impl WorkerProc {
    /// Start a worker with `slots` compute slots and extra flags; waits for its start line.
    pub async fn spawn(db: &str, dir: &Path, slots: usize, extra: &[&str]) -> Self {
        Self::spawn_env(db, dir, slots, extra, &[]).await
    }

    /// Like `spawn`, with extra environment variables (e.g. `RAYON_NUM_THREADS`).
    pub async fn spawn_env(
        db: &str,
        dir: &Path,
        slots: usize,
        extra: &[&str],
        env: &[(&str, &str)],
    ) -> Self {
        let n = WORKERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log = dir.join(format!("worker-{n}.log"));
        let file = std::fs::File::create(&log).expect("worker log");
        let mut child = Command::new(env!("CARGO_BIN_EXE_rockstudy"))
            .args(["worker", "--db", db, "--workers", &slots.to_string()])
            .args(extra)
            .env("RUST_LOG", "info,rockstudy=debug")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(file))
            .spawn()
            .expect("spawn rockstudy worker");
        let id = start_line(&mut child, "rockstudy worker ")
            .await
            .and_then(|rest| rest.split_whitespace().next().map(str::to_string))
            .unwrap_or_else(|| panic!("worker did not start; log:\n{}", read_log(&log)));
        Self { child, id, log }
    }

    pub fn log(&self) -> String {
        read_log(&self.log)
    }

    /// SIGKILL (no goodbye: its leases must expire).
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait for the exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        sigterm(&mut self.child, "worker")
    }
}

impl Drop for WorkerProc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

static WORKERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The rest of the first stdout line of `child` starting with `prefix` (within 30 s).
async fn start_line(child: &mut Child, prefix: &'static str) -> Option<String> {
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut tx = Some(tx);
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some(rest) = line.strip_prefix(prefix) {
                if let Some(tx) = tx.take() {
                    let _ = tx.send(rest.trim().to_string());
                }
            }
        }
    });
    tokio::task::spawn_blocking(move || rx.recv_timeout(Duration::from_secs(30)).ok())
        .await
        .expect("join")
}

/// SIGTERM, then wait (at most 15 s) for the exit status.
fn sigterm(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let pid = child.id().to_string();
    let _ = Command::new("kill").args(["-TERM", &pid]).status();
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return s;
        }
        assert!(Instant::now() < deadline, "{what} did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn dir_path_log(db: &Path) -> PathBuf {
    db.with_file_name("server.log")
}

fn read_log(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}
