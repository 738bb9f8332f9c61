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
    /// A database URL (PostgreSQL), or a SQLite path elsewhere (a tmpfs), instead of the
    /// SQLite file in `dir`.
    pub db: Option<String>,
    /// `--addr` (default `127.0.0.1:0`).
    pub addr: Option<String>,
    /// A command the server runs under, e.g. `prlimit --nofile=256:256 --`.
    pub wrapper: Vec<String>,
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
        let mut cmd = match opts.wrapper.split_first() {
            Some((prog, args)) => {
                let mut c = Command::new(prog);
                c.args(args).arg(env!("CARGO_BIN_EXE_rockstudy"));
                c
            }
            None => Command::new(env!("CARGO_BIN_EXE_rockstudy")),
        };
        cmd.arg("serve")
            .arg("--addr")
            .arg(opts.addr.as_deref().unwrap_or("127.0.0.1:0"))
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

    /// POST a spec with an Idempotency-Key.
    pub async fn submit_keyed(&self, spec: &Value, key: &str) -> reqwest::Response {
        self.req(reqwest::Method::POST, "/v1/studies")
            .header("idempotency-key", key)
            .json(spec)
            .send()
            .await
            .expect("POST")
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
        if std::thread::panicking() {
            let log = self.log();
            let tail: Vec<&str> = log.lines().rev().take(60).collect();
            eprintln!(
                "--- last lines of the server log ---\n{}",
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            );
        }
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

/// Serializes tests that restart the machine's PostgreSQL server against every other
/// test of this binary that uses it (they take it shared, the restart exclusively).
pub static PG_SERVER: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

/// A scratch PostgreSQL database (see `store::testing`), dropped at the end of the test
/// (also when it fails). While it lives, its test holds [`PG_SERVER`] shared, unless
/// the test holds it exclusively already.
pub struct Scratch {
    pub url: String,
    _shared: Option<tokio::sync::RwLockReadGuard<'static, ()>>,
}

impl Scratch {
    /// Panics when no server answers (the tests that need one are `#[ignore]`d and
    /// run by `.ci/run`).
    pub async fn new() -> Self {
        let shared = PG_SERVER.read().await;
        let mut s = Self::while_exclusive().await;
        s._shared = Some(shared);
        s
    }

    /// For a test holding [`PG_SERVER`] exclusively.
    pub async fn while_exclusive() -> Self {
        Self {
            url: rockstudy::service::store::testing::scratch_database().await,
            _shared: None,
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let url = self.url.clone();
        let _ = std::thread::spawn(move || {
            if let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                rt.block_on(rockstudy::service::store::testing::cleanup(&url));
            }
        })
        .join();
    }
}

/// A small tmpfs mounted for one test (this needs root, as CI runs here; a test skips
/// with a note otherwise, or fails when `CI` is set). Unmounted on drop, even when the
/// test fails: declare it before the server that uses it, so the server is stopped
/// first.
pub struct Tmpfs {
    dir: TempDir,
}

impl Tmpfs {
    /// Mount a tmpfs of `size`; fails the test when it cannot (not root): the tests that
    /// need one are `#[ignore]`d and run by `.ci/run`, so a skip never counts as a pass.
    pub fn mount(size: &str) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "the storage fault tests need to mount a tmpfs (run as root)"
        );
        Self { dir }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Fill the file system to the last byte with a filler file.
    pub fn fill(&self) {
        use std::io::Write;
        let mut f = std::fs::File::create(self.path().join("filler")).expect("filler");
        let block = vec![0x5au8; 64 * 1024];
        while f.write_all(&block).is_ok() {}
        let one = [0u8; 1];
        while f.write_all(&one).is_ok() {}
        let _ = f.sync_all();
    }

    /// Give the filler's room back.
    pub fn free(&self) {
        std::fs::remove_file(self.path().join("filler")).expect("remove filler");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let unmounted = Command::new("umount")
            .arg(self.dir.path())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !unmounted {
            // Something still holds a file open: detach it now, it goes when released.
            let _ = Command::new("umount")
                .arg("-l")
                .arg(self.dir.path())
                .status();
        }
    }
}

/// What a fault test asked for and was told: every study answered 202 must later be
/// readable and reach a terminal state; every submission answered 503 must not be
/// half-stored (its Idempotency-Key finds either nothing, or a complete study).
#[derive(Debug, Default)]
pub struct Ledger {
    pub accepted: Vec<String>,
    /// (Idempotency-Key, spec) of submissions answered 503.
    pub refused: Vec<(String, Value)>,
}

static LEDGER_KEYS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

impl Ledger {
    /// Submit `spec` under a fresh key; record the answer. Anything but 202 or a 503
    /// problem with Retry-After fails the test.
    pub async fn submit(&mut self, s: &TestServer, spec: &Value) -> u16 {
        let n = LEDGER_KEYS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let key = format!("ledger-{}-{n}", std::process::id());
        let r = s.submit_keyed(spec, &key).await;
        let status = r.status().as_u16();
        let retry_after = r.headers().get("retry-after").cloned();
        let ct = r
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        match status {
            202 => self
                .accepted
                .push(body["id"].as_str().expect("id").to_string()),
            503 => {
                assert_eq!(ct, "application/problem+json", "{body}");
                assert!(retry_after.is_some(), "503 without Retry-After: {body}");
                self.refused.push((key, spec.clone()));
            }
            other => panic!("a submission got {other}, not 202 or 503: {body}"),
        }
        status
    }

    /// Check the invariant once the fault is gone: every accepted study succeeds and
    /// has its result; every refused one, submitted again with its key, was not stored
    /// before (not replayed) and now runs. `ambiguous_commits`: the store may have
    /// committed a submission whose answer was lost with the connection (PostgreSQL);
    /// such a study must then be complete.
    pub async fn check(&self, s: &TestServer, timeout: Duration, ambiguous_commits: bool) {
        for id in &self.accepted {
            let st = s.wait_terminal(id, timeout).await;
            assert_eq!(st["status"], "succeeded", "{st}");
            let r = s.get(&format!("/v1/studies/{id}/result")).await;
            assert_eq!(r.status(), 200, "accepted study {id} has no result");
        }
        for (key, spec) in &self.refused {
            let r = s.submit_keyed(spec, key).await;
            assert_eq!(r.status(), 202, "resubmitting a refused study");
            let replayed = r.headers().contains_key("idempotent-replayed");
            let id = r.json::<Value>().await.expect("json")["id"]
                .as_str()
                .expect("id")
                .to_string();
            assert!(
                ambiguous_commits || !replayed,
                "a study answered 503 was stored ({id})"
            );
            let st = s.wait_terminal(&id, timeout).await;
            assert_eq!(st["status"], "succeeded", "{st}");
        }
    }
}

/// A spec of about `bytes` bytes (a measured rail profile) that runs in milliseconds.
pub fn padded_spec(bytes: usize) -> Value {
    // Two rails of ~17 characters per sample.
    let n = (bytes / 34).max(4);
    let z: Vec<f64> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f64 / 2000.0 - 0.25 + 1e-9)
        .collect();
    serde_json::json!({"kind":"simulate","speed_mph":15,"duration_s":1,
        "track":{"shape":"profile","profile":{"z_r_in":z,"z_l_in":z}}})
}

impl TestServer {
    /// `PATCH path` with a JSON merge-patch body; (status, body).
    pub async fn patch(&self, path: &str, body: &Value) -> (u16, Value) {
        let r = self
            .req(reqwest::Method::PATCH, path)
            .header("content-type", "application/merge-patch+json")
            .body(body.to_string())
            .send()
            .await
            .expect("PATCH");
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// The events `(name, data)` of the SSE stream at `path` until `stop` says so or
    /// `timeout` passes (whichever comes first); the stream may also end by itself.
    pub async fn sse_until(
        &self,
        path: &str,
        timeout: Duration,
        stop: impl Fn(&[(String, Value)]) -> bool,
    ) -> Vec<(String, Value)> {
        let mut r = self
            .req(reqwest::Method::GET, path)
            .header("accept", "text/event-stream")
            .timeout(timeout + Duration::from_secs(5))
            .send()
            .await
            .expect("GET events");
        assert_eq!(r.status(), 200, "GET {path}");
        let deadline = tokio::time::Instant::now() + timeout;
        let mut buf = String::new();
        let mut out = Vec::new();
        loop {
            let chunk = tokio::time::timeout_at(deadline, r.chunk()).await;
            let Ok(Ok(Some(bytes))) = chunk else { break };
            buf.push_str(&String::from_utf8_lossy(&bytes));
            while let Some(i) = buf.find("\n\n") {
                let block: String = buf.drain(..i + 2).collect();
                let (mut ev, mut data) = (String::from("message"), String::new());
                for line in block.lines() {
                    if let Some(e) = line.strip_prefix("event:") {
                        ev = e.trim().to_string();
                    } else if let Some(d) = line.strip_prefix("data:") {
                        data.push_str(d.trim());
                    }
                }
                if !data.is_empty() {
                    out.push((
                        ev,
                        serde_json::from_str(&data).unwrap_or(Value::String(data)),
                    ));
                }
            }
            if stop(&out) {
                break;
            }
        }
        out
    }
}
