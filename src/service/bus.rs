//! In-process broadcast of study changes, so event streams see every state a study
//! passes through (even one shorter than a poll interval).

use tokio::sync::broadcast;

use crate::service::store::{Status, StoreError, StudyRow};

/// A study's state at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub id: String,
    pub status: Status,
    pub done: i64,
    pub total: i64,
    pub attempts: i64,
    pub error: Option<String>,
    /// A running optimization's best design so far (JSON of `study::Interim`).
    pub best: Option<String>,
}

impl Snapshot {
    pub fn from_row(row: &StudyRow) -> Result<Self, StoreError> {
        Ok(Self {
            id: row.id.clone(),
            status: row.status,
            done: row.progress_done,
            total: row.progress_total,
            attempts: row.attempts,
            error: row.error.clone(),
            best: row.progress_best.clone(),
        })
    }
}

/// What happened to a study.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    Updated(Snapshot),
    Deleted(String),
}

impl Change {
    pub fn id(&self) -> &str {
        match self {
            Change::Updated(s) => &s.id,
            Change::Deleted(id) => id,
        }
    }
}

/// The broadcast channel of changes.
#[derive(Debug, Clone)]
pub struct Bus {
    tx: broadcast::Sender<Change>,
}

impl Default for Bus {
    fn default() -> Self {
        Self::new()
    }
}

impl Bus {
    pub fn new() -> Self {
        let (tx, _) = broadcast::channel(4096);
        Self { tx }
    }

    pub fn publish(&self, change: Change) {
        // No subscriber is fine.
        let _ = self.tx.send(change);
    }

    pub fn updated(&self, row: &StudyRow) {
        if let Ok(s) = Snapshot::from_row(row) {
            self.publish(Change::Updated(s));
        }
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Change> {
        self.tx.subscribe()
    }
}
