//! The runs being watched, refreshed by one background thread: every
//! [`REFRESH`] it polls each run's files and, every
//! [`RESCAN`], looks for runs that appeared or went. Requests read
//! the last published [`Snapshot`] only, so a request never touches the file system and
//! many clients cost no more reading than one.

use crate::discover::{Found, scan};
use crate::watch::{RunView, Watch};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

/// How often the runs' files are polled.
pub const REFRESH: Duration = Duration::from_millis(400);

/// How often the roots are searched again for new or deleted runs.
pub const RESCAN: Duration = Duration::from_secs(2);

/// The runs at one moment.
#[derive(Debug, Default)]
pub struct Snapshot {
    /// Every run, in the discovery order (by name).
    pub runs: Vec<Arc<RunView>>,
    /// The same, by id.
    pub by_id: HashMap<String, Arc<RunView>>,
}

/// The published snapshot, shared by the refresher and the request handlers.
#[derive(Debug, Default)]
pub struct Catalog {
    current: RwLock<Arc<Snapshot>>,
    stop: AtomicBool,
}

impl Catalog {
    /// The last snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        match self.current.read() {
            Ok(g) => g.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    fn publish(&self, s: Snapshot) {
        let s = Arc::new(s);
        match self.current.write() {
            Ok(mut g) => *g = s,
            Err(poisoned) => *poisoned.into_inner() = s,
        }
    }

    /// Asks the refresher thread to stop.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The refresher's own side: the watches.
#[derive(Debug)]
pub struct Refresher {
    roots: Vec<PathBuf>,
    watches: HashMap<String, Watch>,
    order: Vec<String>,
    last_scan: Option<Instant>,
}

impl Refresher {
    /// A refresher of the runs under `roots` (canonical).
    pub fn new(roots: Vec<PathBuf>) -> Refresher {
        Refresher {
            roots,
            watches: HashMap::new(),
            order: Vec::new(),
            last_scan: None,
        }
    }

    /// One round: rescan when due, poll every run, publish.
    pub fn round(&mut self, catalog: &Catalog) {
        if self.last_scan.is_none_or(|t| t.elapsed() >= RESCAN) {
            self.last_scan = Some(Instant::now());
            let found: Vec<Found> = scan(&self.roots);
            self.order = found.iter().map(|f| f.id.clone()).collect();
            let keep: std::collections::HashSet<&String> = self.order.iter().collect();
            self.watches.retain(|id, _| keep.contains(id));
            for f in found {
                self.watches
                    .entry(f.id.clone())
                    .or_insert_with(|| Watch::new(f));
            }
        }
        let mut snapshot = Snapshot::default();
        for id in &self.order {
            if let Some(w) = self.watches.get_mut(id) {
                let view = w.refresh();
                snapshot.by_id.insert(id.clone(), view.clone());
                snapshot.runs.push(view);
            }
        }
        catalog.publish(snapshot);
    }

    /// Rounds every [`REFRESH`] until [`Catalog::stop`].
    pub fn run(mut self, catalog: Arc<Catalog>) {
        while !catalog.stop.load(Ordering::Relaxed) {
            self.round(&catalog);
            std::thread::sleep(REFRESH);
        }
    }
}
