//! GET /v1/studies/{id}/events — Server-Sent Events of state changes and progress.
//!
//! Event `state` on every status change (the first event tells the current state),
//! `progress` when `{done,total}` moves; the stream ends after a terminal state (or with
//! `deleted` when the study is deleted). Changes come from the in-process bus, with a
//! database re-read when the bus lags or is quiet for a while.

use std::collections::HashMap;
use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::{ConnectInfo, Path, State};
use axum::http::Extensions;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::stream::{self, Stream};
use serde::Serialize;
use serde_json::{json, Value};
use tokio::sync::{broadcast, watch};
use tokio::time::Instant;

use crate::service::bus::{Change, Snapshot};
use crate::service::problem::ApiError;
use crate::service::routes::studies::find;
use crate::service::store::{ListFilter, Status, Store};
use crate::service::AppState;

/// Re-read the study when the bus has been quiet this long.
const QUIET: Duration = Duration::from_secs(1);

/// Interval of the keep-alive comments of an event stream.
const SSE_KEEP_ALIVE: Duration = Duration::from_secs(5);

/// Event streams open per client address, capped (`--max-streams-per-client`): 3000
/// idle streams from one client would otherwise cost ~130 MB and as many sockets.
#[derive(Debug, Default)]
pub struct ClientStreams {
    open: Mutex<HashMap<IpAddr, usize>>,
}

/// One open stream of a client; closing the stream (dropping it) gives the slot back.
pub struct StreamSlot {
    streams: Arc<ClientStreams>,
    ip: IpAddr,
}

impl ClientStreams {
    /// A slot for a new stream of `ip`, or `None` when it holds `limit` already.
    pub fn open(self: &Arc<Self>, ip: IpAddr, limit: usize) -> Option<StreamSlot> {
        let mut m = self.open.lock().ok()?;
        let n = m.entry(ip).or_default();
        if *n >= limit {
            return None;
        }
        *n += 1;
        Some(StreamSlot {
            streams: self.clone(),
            ip,
        })
    }

    pub fn count(&self, ip: IpAddr) -> usize {
        self.open
            .lock()
            .ok()
            .and_then(|m| m.get(&ip).copied())
            .unwrap_or(0)
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        if let Ok(mut m) = self.streams.open.lock() {
            if let Some(n) = m.get_mut(&self.ip) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    m.remove(&self.ip);
                }
            }
        }
    }
}

struct Cursor {
    _slot: Option<StreamSlot>,
    store: Store,
    id: String,
    rx: broadcast::Receiver<Change>,
    last: Option<Snapshot>,
    pending: Option<Change>,
    /// When the database is re-read if nothing about this study comes before.
    quiet_until: Instant,
    ended: bool,
    shutdown: watch::Receiver<bool>,
}

/// The best so far of a snapshot as JSON (null when none).
fn best_of(s: &Snapshot) -> Value {
    s.best
        .as_deref()
        .and_then(|b| serde_json::from_str(b).ok())
        .unwrap_or(Value::Null)
}

/// The data of a `state` event.
#[derive(Serialize, schemars::JsonSchema)]
pub struct StateEvent<'a> {
    pub id: &'a str,
    pub status: Status,
    pub progress: EventProgress,
    pub attempts: i64,
    pub error: Option<&'a str>,
}

/// A study's progress in an event: `best` is always there (null when there is none), so a
/// client following the stream clears what it shows when it goes.
#[derive(Serialize, schemars::JsonSchema)]
pub struct EventProgress {
    #[schemars(range(min = 0))]
    pub done: i64,
    #[schemars(range(min = 0))]
    pub total: i64,
    #[schemars(with = "Option<rockstudy_core::study::Interim>")]
    pub best: Value,
}

fn state_event(s: &Snapshot) -> Event {
    let data = StateEvent {
        id: &s.id,
        status: s.status,
        progress: EventProgress {
            done: s.done,
            total: s.total,
            best: best_of(s),
        },
        attempts: s.attempts,
        error: s.error.as_deref(),
    };
    Event::default()
        .event("state")
        .data(serde_json::to_string(&data).unwrap_or_default())
}

impl Cursor {
    async fn reread(&self) -> Option<Change> {
        match self.store.get(&self.id).await {
            Ok(Some(row)) => Snapshot::from_row(&row).ok().map(Change::Updated),
            Ok(None) => Some(Change::Deleted(self.id.clone())),
            Err(e) => {
                tracing::warn!(study = %self.id, error = %e, "events: cannot read study");
                None
            }
        }
    }

    /// The next change of this study. The database is re-read when nothing about this
    /// study has come for [`QUIET`]: the deadline moves only with this study's own
    /// news (or a re-read), never with the bus traffic of other studies, so a study
    /// coordinated by another node is followed even while this one is busy.
    async fn next_change(&mut self) -> Option<Change> {
        if let Some(c) = self.pending.take() {
            self.quiet_until = Instant::now() + QUIET;
            return Some(c);
        }
        loop {
            tokio::select! {
                r = self.rx.recv() => match r {
                    Ok(c) if c.id() == self.id => {
                        self.quiet_until = Instant::now() + QUIET;
                        return Some(c);
                    }
                    Ok(_) => {}
                    Err(broadcast::error::RecvError::Lagged(_)) => {
                        self.quiet_until = Instant::now() + QUIET;
                        if let Some(c) = self.reread().await {
                            return Some(c);
                        }
                    }
                    Err(broadcast::error::RecvError::Closed) => return None,
                },
                _ = tokio::time::sleep_until(self.quiet_until) => {
                    self.quiet_until = Instant::now() + QUIET;
                    if let Some(c) = self.reread().await {
                        return Some(c);
                    }
                }
                r = self.shutdown.changed() => {
                    if r.is_err() || *self.shutdown.borrow() {
                        return None;
                    }
                }
            }
        }
    }
}

async fn next_event(mut c: Cursor) -> Option<(Result<Event, Infallible>, Cursor)> {
    if c.ended {
        return None;
    }
    loop {
        let snap = match c.next_change().await? {
            Change::Deleted(id) => {
                c.ended = true;
                return Some((Ok(Event::default().event("deleted").data(id)), c));
            }
            Change::Updated(s) => s,
        };
        let status_changed = c.last.as_ref().map(|l| l.status) != Some(snap.status);
        let progress_changed = c.last.as_ref().map(|l| (l.done, l.total, &l.best))
            != Some((snap.done, snap.total, &snap.best));
        if status_changed {
            c.ended = snap.status.is_terminal();
            let ev = state_event(&snap);
            c.last = Some(snap);
            return Some((Ok(ev), c));
        }
        if progress_changed {
            let ev = Event::default().event("progress").data(
                json!({ "done": snap.done, "total": snap.total, "best": best_of(&snap) })
                    .to_string(),
            );
            c.last = Some(snap);
            return Some((Ok(ev), c));
        }
    }
}

pub async fn events(
    State(state): State<AppState>,
    Path(id): Path<String>,
    extensions: Extensions,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let limit = state.settings.http.max_streams_per_client;
    // The peer's address, set by the server on every request (`service::server`).
    let slot = match extensions.get::<ConnectInfo<SocketAddr>>() {
        Some(ConnectInfo(addr)) => Some(
            state
                .streams
                .open(addr.ip(), limit)
                .ok_or(ApiError::TooManyStreams { limit })?,
        ),
        None => None,
    };
    // Subscribe before reading, so no change between the read and the stream is lost.
    let rx = state.bus.subscribe();
    let row = find(&state, &id).await?;
    let first = Snapshot::from_row(&row)?;
    let cursor = Cursor {
        _slot: slot,
        store: state.store.clone(),
        id: row.id.clone(),
        rx,
        last: None,
        pending: Some(Change::Updated(first)),
        quiet_until: Instant::now() + QUIET,
        ended: false,
        shutdown: state.shutdown.clone(),
    };
    let stream = stream::unfold(cursor, next_event);
    // A comment every 5 s keeps proxies from closing the stream and finds clients that
    // went away (the write fails), which gives their stream slot back.
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(SSE_KEEP_ALIVE)))
}

// ------------------------------------------------------------ all studies

/// How often the multiplexed stream re-reads the active and newest studies (it follows
/// studies of other nodes, whose changes reach this node only through the database).
const ALL_POLL: Duration = Duration::from_secs(2);

/// The multiplexed stream ends after this long without news (clients reconnect), so an
/// idle stream does not hold a slot for ever.
const ALL_IDLE_END: Duration = Duration::from_secs(8);

/// Newest studies looked at on each re-read (so new ones appear even when they end
/// between two reads).
const ALL_NEWEST: i64 = 20;

/// Most queued or running studies followed by the re-read.
const ALL_ACTIVE: i64 = 500;

struct AllCursor {
    _slot: Option<StreamSlot>,
    store: Store,
    rx: broadcast::Receiver<Change>,
    /// The last state sent (or seen at the start) of every study the stream knows.
    last: HashMap<String, Snapshot>,
    out: std::collections::VecDeque<Event>,
    poll_at: Instant,
    idle_until: Instant,
    first: bool,
    shutdown: watch::Receiver<bool>,
}

fn progress_event(s: &Snapshot) -> Event {
    Event::default().event("progress").data(
        json!({ "id": s.id, "done": s.done, "total": s.total, "status": s.status, "best": best_of(s) })
            .to_string(),
    )
}

impl AllCursor {
    /// Queue the event that tells `snap` to a client that last saw `self.last[id]`.
    fn offer(&mut self, snap: Snapshot) {
        let ev = match self.last.get(&snap.id) {
            Some(l) if l == &snap => return,
            Some(l) if l.status == snap.status => progress_event(&snap),
            _ => state_event(&snap),
        };
        self.out.push_back(ev);
        self.last.insert(snap.id.clone(), snap);
    }

    fn deleted(&mut self, id: String) {
        if self.last.remove(&id).is_some() {
            self.out.push_back(
                Event::default()
                    .event("deleted")
                    .data(json!({ "id": id }).to_string()),
            );
        }
    }

    /// Re-read the active and newest studies; at the start, only the active ones are
    /// told (the newest ended ones are remembered, so that only later ones are news).
    async fn poll(&mut self) {
        let mut rows = Vec::new();
        for status in [Status::Queued, Status::Running] {
            let f = ListFilter {
                status: Some(status),
                limit: ALL_ACTIVE,
                ..Default::default()
            };
            match self.store.list(&f).await {
                Ok(r) => rows.extend(r),
                Err(e) => {
                    tracing::warn!(error = %e, "events: cannot list studies");
                    return;
                }
            }
        }
        let newest = ListFilter {
            limit: ALL_NEWEST,
            ..Default::default()
        };
        let newest = self.store.list(&newest).await.unwrap_or_default();
        let mut seen = std::collections::HashSet::new();
        for row in rows {
            if let Ok(s) = Snapshot::from_row(&row) {
                seen.insert(s.id.clone());
                self.offer(s);
            }
        }
        for row in newest {
            let Ok(s) = Snapshot::from_row(&row) else {
                continue;
            };
            if seen.insert(s.id.clone()) {
                if self.first {
                    self.last.insert(s.id.clone(), s);
                } else {
                    self.offer(s);
                }
            }
        }
        // Studies last seen active that are no longer: ended or deleted.
        let gone: Vec<String> = self
            .last
            .iter()
            .filter(|(id, s)| !s.status.is_terminal() && !seen.contains(*id))
            .map(|(id, _)| id.clone())
            .collect();
        for id in gone {
            match self.store.get(&id).await {
                Ok(Some(row)) => {
                    if let Ok(s) = Snapshot::from_row(&row) {
                        self.offer(s);
                    }
                }
                Ok(None) => self.deleted(id),
                Err(e) => tracing::warn!(study = %id, error = %e, "events: cannot read study"),
            }
        }
        self.first = false;
    }

    /// The next event, or `None` when the stream ends (idle, shutdown, bus closed).
    async fn next(&mut self) -> Option<Event> {
        loop {
            if let Some(ev) = self.out.pop_front() {
                self.idle_until = Instant::now() + ALL_IDLE_END;
                return Some(ev);
            }
            tokio::select! {
                r = self.rx.recv() => match r {
                    Ok(Change::Updated(s)) => self.offer(s),
                    Ok(Change::Deleted(id)) => self.deleted(id),
                    Err(broadcast::error::RecvError::Lagged(_)) => self.poll_at = Instant::now(),
                    Err(broadcast::error::RecvError::Closed) => return None,
                },
                _ = tokio::time::sleep_until(self.poll_at) => {
                    self.poll_at = Instant::now() + ALL_POLL;
                    self.poll().await;
                }
                _ = tokio::time::sleep_until(self.idle_until) => return None,
                r = self.shutdown.changed() => {
                    if r.is_err() || *self.shutdown.borrow() {
                        return None;
                    }
                }
            }
        }
    }
}

/// GET /v1/events — one stream for every study: `state` (status changes, and at the
/// start the state of every queued or running study), `progress` (`{id, done, total,
/// status}`) and `deleted` (`{id}`), new studies included. Ends after 8 s without news;
/// clients reconnect (and are told the active studies again).
pub async fn all_events(
    State(state): State<AppState>,
    extensions: Extensions,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let limit = state.settings.http.max_streams_per_client;
    let slot = match extensions.get::<ConnectInfo<SocketAddr>>() {
        Some(ConnectInfo(addr)) => Some(
            state
                .streams
                .open(addr.ip(), limit)
                .ok_or(ApiError::TooManyStreams { limit })?,
        ),
        None => None,
    };
    let mut cursor = AllCursor {
        _slot: slot,
        store: state.store.clone(),
        rx: state.bus.subscribe(),
        last: HashMap::new(),
        out: Default::default(),
        poll_at: Instant::now() + ALL_POLL,
        idle_until: Instant::now() + ALL_IDLE_END,
        first: true,
        shutdown: state.shutdown.clone(),
    };
    // The first read now, so a database fault is an error answer, not an empty stream.
    cursor.poll().await;
    cursor
        .out
        .push_front(Event::default().event("hello").data("{}"));
    let stream = stream::unfold(cursor, |mut c| async move {
        c.next().await.map(|ev| (Ok(ev), c))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(SSE_KEEP_ALIVE)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_client_gets_its_limit_of_streams_and_a_closed_one_frees_a_slot() {
        let s = Arc::new(ClientStreams::default());
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let one = s.open(a, 2).unwrap();
        let _two = s.open(a, 2).unwrap();
        assert!(s.open(a, 2).is_none());
        assert!(s.open(b, 2).is_some(), "other clients are not affected");
        drop(one);
        assert_eq!(s.count(a), 1);
        assert!(s.open(a, 2).is_some());
    }

    /// Defect: the quiet-period timer restarted on every bus message about another
    /// study, so a study coordinated by another node (whose changes reach this node only
    /// through the database) was never re-read while this node was busy.
    #[tokio::test]
    async fn a_busy_bus_about_other_studies_does_not_delay_the_reread() {
        use crate::service::bus::Bus;
        use crate::service::store::{Inserted, NewStudy};

        let dir = tempfile::tempdir().unwrap();
        let store = Store::connect(&dir.path().join("t.db").display().to_string())
            .await
            .unwrap();
        let new = NewStudy {
            kind: "simulate".into(),
            spec: json!({"kind": "simulate", "speed_mph": 15}),
            total: 1,
            idempotency_key: None,
            quick: false,
            meta: Default::default(),
        };
        let Inserted::Created(row) = store.insert(new, 10).await.unwrap() else {
            panic!("not created")
        };
        let bus = Bus::new();
        let (_stop, shutdown) = watch::channel(false);
        let mut cursor = Cursor {
            _slot: None,
            store: store.clone(),
            id: row.id.clone(),
            rx: bus.subscribe(),
            last: None,
            pending: Some(Change::Updated(Snapshot::from_row(&row).unwrap())),
            quiet_until: Instant::now() + QUIET,
            ended: false,
            shutdown,
        };
        assert!(cursor.next_change().await.is_some(), "the first state");
        // Another study's changes, ten a second.
        let noise = tokio::spawn(async move {
            loop {
                bus.publish(Change::Deleted("another-study".into()));
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        let started = Instant::now();
        let next = tokio::time::timeout(QUIET * 3, cursor.next_change()).await;
        noise.abort();
        match next {
            Ok(Some(Change::Updated(s))) => assert_eq!(s.id, row.id),
            other => panic!("no re-read within {:?}: {other:?}", QUIET * 3),
        }
        assert!(started.elapsed() >= QUIET / 2, "{:?}", started.elapsed());
        store.close().await;
    }
}
