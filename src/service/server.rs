//! The HTTP/1.1 server: an accept loop over hyper connections with connection hygiene.
//!
//! `axum::serve` has no timeouts and no connection limit: a client that opens
//! connections and sends nothing, sends its headers a byte at a time, or never finishes
//! its body keeps a socket and a file descriptor for good, until the process runs out of
//! them and `/healthz` stops answering. Here every connection is watched:
//!
//! - **header timeout**: once the first byte of a request arrives, its complete head
//!   must arrive within `--header-timeout-s`, or the connection is closed;
//! - **keep-alive timeout**: a connection with no request in progress (a new one, or
//!   an idle keep-alive one) is closed after `--keep-alive-s` without traffic;
//! - **body timeout**: `POST /v1/studies` reads its body within `--body-timeout-s`
//!   (408 otherwise; see `routes::studies`);
//! - **send timeout**: a client that stops reading its response (the socket accepts
//!   nothing for `--keep-alive-s`) is cut off, so it cannot hold a heavy-read permit;
//! - **connection cap**: at most `--max-connections` (lowered to fit the process's
//!   open-file limit) are open; at the cap, a new connection closes the oldest one that
//!   has no request in progress (an idle or slow one), and when every connection is busy
//!   it is answered 503 at once. So a crowd of slow clients cannot lock out a new one.
//!
//! Each request carries the peer's address (`ConnectInfo<SocketAddr>`), which the
//! per-client limit on event streams uses.

use std::collections::HashMap;
use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::ConnectInfo;
use axum::http::{Request, Response};
use axum::Router;
use hyper::body::{Frame, Incoming, SizeHint};
use hyper_util::rt::TokioIo;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, Notify};
use tower::ServiceExt;

use crate::service::config::HttpLimits;

/// Descriptors kept free for the database, logs and the process itself when the
/// connection cap is fitted to the open-file limit.
const FD_RESERVE: usize = 128;

/// How long the server waits for open connections to finish after shutdown begins.
const DRAIN: Duration = Duration::from_secs(15);

const IDLE: u8 = 0;
const HEAD: u8 = 1;
const BUSY: u8 = 2;

/// Monotonic milliseconds since the server started.
#[derive(Clone, Copy)]
struct Clock(Instant);

impl Clock {
    fn now(self) -> u64 {
        u64::try_from(self.0.elapsed().as_millis()).unwrap_or(u64::MAX)
    }
}

/// What the server knows about one connection.
struct Conn {
    /// `IDLE` (no request in progress), `HEAD` (a request's head is arriving) or `BUSY`.
    phase: AtomicU8,
    /// When the current phase began [clock ms].
    since: AtomicU64,
    /// Requests whose response has not been sent completely.
    in_flight: AtomicUsize,
    /// Since when the socket has refused the bytes there are to send [clock ms + 1;
    /// 0 = not blocked].
    write_blocked: AtomicU64,
    /// Raised to close the connection at once (evicted).
    close: Notify,
    clock: Clock,
}

impl Conn {
    fn new(clock: Clock) -> Self {
        Self {
            phase: AtomicU8::new(IDLE),
            since: AtomicU64::new(clock.now()),
            in_flight: AtomicUsize::new(0),
            write_blocked: AtomicU64::new(0),
            close: Notify::new(),
            clock,
        }
    }

    /// A write to the socket returned: `progress` when it took bytes, else it is full.
    fn on_write(&self, progress: bool) {
        if progress {
            self.write_blocked.store(0, Ordering::SeqCst);
        } else {
            let _ = self.write_blocked.compare_exchange(
                0,
                self.clock.now() + 1,
                Ordering::SeqCst,
                Ordering::SeqCst,
            );
        }
    }

    fn set(&self, phase: u8) {
        self.since.store(self.clock.now(), Ordering::SeqCst);
        self.phase.store(phase, Ordering::SeqCst);
    }

    /// Bytes arrived: a request head starts if none is in progress.
    fn on_read(&self) {
        if self.in_flight.load(Ordering::SeqCst) == 0 && self.phase.load(Ordering::SeqCst) == IDLE {
            self.set(HEAD);
        }
    }

    fn begin(&self) {
        self.in_flight.fetch_add(1, Ordering::SeqCst);
        self.set(BUSY);
    }

    fn end(&self) {
        if self.in_flight.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.set(IDLE);
        }
    }

    /// Why the connection must close now, if it must.
    fn expired(&self, limits: &HttpLimits) -> Option<&'static str> {
        let now = self.clock.now();
        let blocked = self.write_blocked.load(Ordering::SeqCst);
        if blocked > 0 && Duration::from_millis(now.saturating_sub(blocked - 1)) > limits.keep_alive
        {
            return Some("the client stopped reading its response");
        }
        let age = Duration::from_millis(now.saturating_sub(self.since.load(Ordering::SeqCst)));
        match self.phase.load(Ordering::SeqCst) {
            IDLE if age > limits.keep_alive => Some("idle past the keep-alive timeout"),
            HEAD if age > limits.header_timeout => Some("request head not complete in time"),
            _ => None,
        }
    }

    /// Eviction order: connections without a request in progress, oldest phase first.
    fn evictable_since(&self) -> Option<u64> {
        (self.phase.load(Ordering::SeqCst) != BUSY).then(|| self.since.load(Ordering::SeqCst))
    }
}

/// Counts a request in flight until its response body is dropped (sent or abandoned).
struct InFlight(Arc<Conn>);

impl InFlight {
    fn enter(conn: Arc<Conn>) -> Self {
        conn.begin();
        Self(conn)
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.end();
    }
}

/// A response body that holds its request's [`InFlight`] until it is done.
struct TrackedBody {
    inner: Body,
    _guard: InFlight,
}

impl hyper::body::Body for TrackedBody {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// The socket, noting when bytes arrive.
struct TrackedIo {
    inner: TcpStream,
    conn: Arc<Conn>,
}

impl TrackedIo {
    fn note_write(&self, r: &Poll<io::Result<usize>>) {
        match r {
            Poll::Pending => self.conn.on_write(false),
            Poll::Ready(Ok(n)) if *n > 0 => self.conn.on_write(true),
            _ => {}
        }
    }
}

impl AsyncRead for TrackedIo {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.conn.on_read();
        }
        r
    }
}

impl AsyncWrite for TrackedIo {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let r = Pin::new(&mut self.inner).poll_write(cx, buf);
        self.note_write(&r);
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let r = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        self.note_write(&r);
        r
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// The open connections.
#[derive(Default)]
struct Registry {
    conns: Mutex<HashMap<u64, Arc<Conn>>>,
    next: AtomicU64,
    /// Signalled when a connection closes.
    removed: Notify,
}

impl Registry {
    fn add(&self, conn: Arc<Conn>) -> u64 {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut m) = self.conns.lock() {
            m.insert(id, conn);
        }
        id
    }

    fn remove(&self, id: u64) {
        if let Ok(mut m) = self.conns.lock() {
            m.remove(&id);
        }
        self.removed.notify_waiters();
    }

    fn len(&self) -> usize {
        self.conns.lock().map_or(0, |m| m.len())
    }

    /// Wait (at most `timeout`) until fewer than `n` connections are open.
    async fn below(&self, n: usize, timeout: Duration) -> bool {
        let deadline = tokio::time::sleep(timeout);
        tokio::pin!(deadline);
        loop {
            let removed = self.removed.notified();
            tokio::pin!(removed);
            removed.as_mut().enable();
            if self.len() < n {
                return true;
            }
            tokio::select! {
                _ = removed => {}
                _ = &mut deadline => return false,
            }
        }
    }

    /// Make room for one more: close the oldest connection with no request in progress.
    /// False when every connection is busy.
    fn evict_one(&self) -> bool {
        let victim = self.conns.lock().ok().and_then(|m| {
            m.values()
                .filter_map(|c| c.evictable_since().map(|s| (s, c.clone())))
                .min_by_key(|(s, _)| *s)
                .map(|(_, c)| c)
        });
        match victim {
            Some(c) => {
                c.close.notify_one();
                true
            }
            None => false,
        }
    }
}

/// The process's soft limit on open files (Linux: `/proc/self/limits`).
fn open_file_limit() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = text.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

/// `--max-connections`, lowered to fit the open-file limit.
pub fn connection_cap(max: usize) -> usize {
    match open_file_limit() {
        Some(limit) => max.min(limit.saturating_sub(FD_RESERVE).max(16)),
        None => max,
    }
}

/// Accept errors that concern one connection only (the loop goes on at once).
fn is_connection_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    )
}

/// Answer a connection that cannot be served (every slot busy) and close it.
async fn reject_busy(mut tcp: TcpStream) {
    const BODY: &str = "{\"type\":\"https://rockstudy.dev/problems/unavailable\",\
        \"title\":\"Service unavailable\",\"status\":503,\
        \"detail\":\"every connection of this server is busy; retry later\"}";
    let head = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n\
         retry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{BODY}",
        BODY.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), tcp.write_all(head.as_bytes())).await;
}

/// Serve `app` on `listener` until `signal` resolves; then stop accepting, let open
/// requests finish (at most [`DRAIN`]) and return.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: HttpLimits,
    signal: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let clock = Clock(Instant::now());
    let cap = connection_cap(limits.max_connections);
    if cap < limits.max_connections {
        tracing::info!(
            max_connections = cap,
            "connection cap lowered to fit the open-file limit"
        );
    }
    let limits = Arc::new(limits);
    let registry = Arc::new(Registry::default());
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut signal = std::pin::pin!(signal);
    loop {
        let accepted = tokio::select! {
            _ = &mut signal => break,
            r = listener.accept() => r,
        };
        let (tcp, peer) = match accepted {
            Ok(x) => x,
            Err(e) if is_connection_error(&e) => continue,
            Err(e) => {
                // Out of descriptors (EMFILE) and the like: wait for some to close.
                tracing::warn!(error = %e, "cannot accept a connection");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        if registry.len() >= cap {
            // Close the oldest idle or slow connection and wait for its descriptor to
            // be free, so a burst of connections never runs the process out of them.
            if !registry.evict_one() || !registry.below(cap, Duration::from_millis(200)).await {
                tokio::spawn(reject_busy(tcp));
                continue;
            }
        }
        let _ = tcp.set_nodelay(true);
        let conn = Arc::new(Conn::new(clock));
        let id = registry.add(conn.clone());
        let task = connection(
            tcp,
            peer,
            conn,
            app.clone(),
            limits.clone(),
            stop_rx.clone(),
        );
        let registry = registry.clone();
        tokio::spawn(async move {
            task.await;
            registry.remove(id);
        });
    }
    drop(listener);
    let _ = stop_tx.send(true);
    if !registry.below(1, DRAIN).await {
        tracing::warn!(
            open = registry.len(),
            "connections still open after the drain period; closing them"
        );
    }
    Ok(())
}

/// Serve one connection until it ends, times out, is evicted or the server stops.
async fn connection(
    tcp: TcpStream,
    peer: SocketAddr,
    conn: Arc<Conn>,
    app: Router,
    limits: Arc<HttpLimits>,
    mut stop: watch::Receiver<bool>,
) {
    let io = TokioIo::new(TrackedIo {
        inner: tcp,
        conn: conn.clone(),
    });
    let tracked = conn.clone();
    let service = hyper::service::service_fn(move |req: Request<Incoming>| {
        let mut req = req.map(Body::new);
        req.extensions_mut().insert(ConnectInfo(peer));
        let guard = InFlight::enter(tracked.clone());
        let call = app.clone().oneshot(req);
        async move {
            let resp: Response<Body> = match call.await {
                Ok(r) => r,
                Err(never) => match never {},
            };
            Ok::<_, Infallible>(resp.map(|inner| TrackedBody {
                inner,
                _guard: guard,
            }))
        }
    });
    let mut http = hyper::server::conn::http1::Builder::new();
    http.keep_alive(true);
    let mut served = std::pin::pin!(http.serve_connection(io, service));
    let tick = (limits.header_timeout.min(limits.keep_alive) / 4)
        .clamp(Duration::from_millis(50), Duration::from_secs(1));
    let mut ticks = tokio::time::interval(tick);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut stopping = *stop.borrow();
    if stopping {
        served.as_mut().graceful_shutdown();
    }
    loop {
        tokio::select! {
            r = served.as_mut() => {
                if let Err(e) = r {
                    tracing::debug!(%peer, error = %e, "connection ended with an error");
                }
                return;
            }
            _ = conn.close.notified() => {
                tracing::debug!(%peer, "connection closed to make room for a new one");
                return;
            }
            _ = ticks.tick() => {
                if let Some(why) = conn.expired(&limits) {
                    tracing::debug!(%peer, why, "connection closed");
                    return;
                }
            }
            r = stop.changed(), if !stopping => {
                if r.is_err() || *stop.borrow() {
                    stopping = true;
                    served.as_mut().graceful_shutdown();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> HttpLimits {
        HttpLimits {
            header_timeout: Duration::from_millis(100),
            keep_alive: Duration::from_millis(200),
            body_timeout: Duration::from_secs(1),
            max_connections: 4,
            max_streams_per_client: 2,
            heavy_reads: 1,
            read_cache_bytes: 0,
        }
    }

    #[test]
    fn phases_expire_on_their_own_timeouts_and_a_busy_one_when_its_client_stops_reading() {
        let c = Conn::new(Clock(Instant::now()));
        assert_eq!(c.expired(&limits()), None);
        c.on_read();
        assert_eq!(c.phase.load(Ordering::SeqCst), HEAD);
        std::thread::sleep(Duration::from_millis(120));
        assert!(c.expired(&limits()).is_some_and(|w| w.contains("head")));
        c.begin();
        std::thread::sleep(Duration::from_millis(250));
        assert_eq!(c.expired(&limits()), None);
        assert_eq!(c.evictable_since(), None);
        // Bytes of a body while busy do not start a head.
        c.on_read();
        assert_eq!(c.phase.load(Ordering::SeqCst), BUSY);
        // A client that stops reading is cut off even while busy.
        c.on_write(false);
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(c.expired(&limits()), None);
        std::thread::sleep(Duration::from_millis(150));
        assert!(c
            .expired(&limits())
            .is_some_and(|w| w.contains("stopped reading")));
        c.on_write(true);
        assert_eq!(c.expired(&limits()), None);
        c.end();
        assert_eq!(c.phase.load(Ordering::SeqCst), IDLE);
        assert!(c.evictable_since().is_some());
        std::thread::sleep(Duration::from_millis(220));
        assert!(c
            .expired(&limits())
            .is_some_and(|w| w.contains("keep-alive")));
    }

    #[test]
    fn the_oldest_connection_without_a_request_is_evicted_first() {
        let clock = Clock(Instant::now());
        let r = Registry::default();
        let busy = Arc::new(Conn::new(clock));
        busy.begin();
        r.add(busy.clone());
        assert!(!r.evict_one(), "a busy connection is never evicted");
        let old = Arc::new(Conn::new(clock));
        r.add(old.clone());
        std::thread::sleep(Duration::from_millis(5));
        let young = Arc::new(Conn::new(clock));
        r.add(young);
        assert!(r.evict_one());
        // The permit is stored: the old connection's task sees it at once.
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            tokio::time::timeout(Duration::from_millis(100), old.close.notified())
                .await
                .expect("the oldest idle connection was told to close");
        });
    }

    #[test]
    fn the_cap_fits_the_open_file_limit() {
        let cap = connection_cap(usize::MAX);
        if let Some(limit) = open_file_limit() {
            assert!(cap < limit, "{cap} >= {limit}");
        }
        assert!(connection_cap(8) <= 8);
    }
}
