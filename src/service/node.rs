//! A node of the cluster: its identity in the `nodes` table, its heartbeat, and the
//! housekeeping every worker node does (failing work whose leases expired with no
//! attempts left). `rockstudy serve` and `rockstudy worker` both run one.

use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinSet;

use crate::service::coordinator;
use crate::service::store::{channel, Backend, Lane, NodeInfo, Status};
use crate::service::telemetry::state_change;
use crate::service::worker::{self, WorkerContext};

/// Who this process is.
pub fn identity(name: Option<&str>, role: &str, slots: usize) -> NodeInfo {
    let host = hostname();
    let pid = std::process::id();
    NodeInfo {
        id: uuid::Uuid::new_v4().to_string(),
        name: name
            .map(str::to_string)
            .unwrap_or_else(|| format!("{host}:{pid}")),
        host,
        pid,
        role: role.to_string(),
        slots,
        version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

fn hostname() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".into())
}

/// How often a node heartbeats: a third of the lease, so two beats may be missed before
/// the node counts as lost.
pub fn heartbeat_interval(lease: Duration) -> Duration {
    (lease / 3).clamp(Duration::from_millis(100), Duration::from_secs(5))
}

/// Spawn the node's work: `slots` compute slots, as many coordinators, `quick` more of
/// each for the quick lane, and the heartbeat.
pub fn spawn(
    set: &mut JoinSet<()>,
    ctx: &WorkerContext,
    slots: usize,
    quick: usize,
    shutdown: &watch::Receiver<bool>,
) {
    let lanes = (0..slots)
        .map(|n| (n, Lane::Normal))
        .chain((slots..slots + quick).map(|n| (n, Lane::Quick)));
    for (n, lane) in lanes {
        set.spawn(worker::run_slot(n, ctx.clone(), shutdown.clone(), lane));
        set.spawn(coordinator::run_coordinator(
            n,
            ctx.clone(),
            shutdown.clone(),
            lane,
        ));
    }
    set.spawn(heartbeat(ctx.clone(), slots > 0, shutdown.clone()));
    if slots > 0 && ctx.store.backend() == Backend::Postgres {
        set.spawn(listen(ctx.clone(), shutdown.clone()));
    }
}

/// Turn other nodes' notifications into in-process wake-ups of idle coordinators, idle
/// compute slots and coordinators waiting for chunks. Lost notifications (while the
/// connection is down) only cost a poll interval.
async fn listen(ctx: WorkerContext, mut shutdown: watch::Receiver<bool>) {
    loop {
        let mut listener = loop {
            match ctx.store.listener().await {
                Ok(Some(l)) => break l,
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot LISTEN; polling only, retrying");
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_secs(5)) => {}
                        _ = shutdown.changed() => return,
                    }
                }
            }
        };
        loop {
            tokio::select! {
                n = listener.recv() => match n {
                    Ok(n) => match n.channel() {
                        channel::STUDIES => ctx.wake.notify_waiters(),
                        channel::CHUNKS => ctx.chunks_planned.notify_waiters(),
                        channel::CHUNK_DONE => ctx.chunk_finished.notify_waiters(),
                        _ => {}
                    },
                    Err(e) => {
                        tracing::warn!(error = %e, "LISTEN connection lost; reconnecting");
                        break;
                    }
                },
                _ = shutdown.changed() => return,
            }
        }
    }
}

/// Heartbeat until shutdown, then mark the node stopped. Worker nodes also fail the work
/// whose leases expired with no attempts left.
async fn heartbeat(ctx: WorkerContext, reap: bool, mut shutdown: watch::Receiver<bool>) {
    let every = heartbeat_interval(ctx.node.lease);
    loop {
        if let Err(e) = ctx.store.node_heartbeat(&ctx.node.id).await {
            tracing::warn!(error = %e, "cannot write the node heartbeat");
        }
        if reap {
            match ctx.store.reap_expired(ctx.node.max_attempts).await {
                Ok(rows) => {
                    for r in rows {
                        ctx.bus.updated(&r);
                        let to = r.status;
                        state_change(
                            &r.id,
                            &r.kind,
                            Status::Running,
                            to,
                            r.attempts,
                            r.error.as_deref(),
                        );
                    }
                }
                Err(e) => tracing::warn!(error = %e, "cannot check expired leases"),
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            r = shutdown.changed() => {
                if r.is_err() || *shutdown.borrow() {
                    break;
                }
            }
        }
    }
    if let Err(e) = ctx.store.node_stopped(&ctx.node.id).await {
        tracing::warn!(error = %e, "cannot mark the node stopped");
    }
}
