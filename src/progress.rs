//! How long-running library work (`generate`, `stress`) says how far it has got. The library prints
//! nothing: it calls a [`Progress`], which the binary implements with a progress bar and a test or an
//! embedding program implements as it likes ([`Silent`] ignores everything).

/// Receives the progress of one task: [`Progress::start`] once, then [`Progress::advance`] per step and
/// [`Progress::note`] for a line worth showing, then [`Progress::finish`]. Called from worker threads.
pub trait Progress: Send + Sync {
    /// A task named `task` (`"generate"`, `"stress"`) of `total` steps counted in `unit` (`"frames"`) starts.
    fn start(&self, _task: &str, _unit: &str, _total: u64) {}
    /// The step now running (a frame, a grid point), by name.
    fn current(&self, _what: &str) {}
    /// `steps` more steps are done.
    fn advance(&self, _steps: u64) {}
    /// A line for the user that is not an error (e.g. how many points an earlier run already did).
    fn note(&self, _line: &str) {}
    /// The task is over (successfully or not).
    fn finish(&self) {}
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Progress for Silent {}

/// Counts what it is told; for tests of the reporting itself.
#[cfg(test)]
#[derive(Debug, Default)]
pub struct Counter {
    pub started: std::sync::atomic::AtomicU64,
    pub total: std::sync::atomic::AtomicU64,
    pub steps: std::sync::atomic::AtomicU64,
    pub finished: std::sync::atomic::AtomicU64,
    pub notes: std::sync::Mutex<Vec<String>>,
}

#[cfg(test)]
impl Progress for Counter {
    fn start(&self, _task: &str, _unit: &str, total: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        self.started.fetch_add(1, Relaxed);
        self.total.store(total, Relaxed);
    }
    fn advance(&self, steps: u64) {
        self.steps
            .fetch_add(steps, std::sync::atomic::Ordering::Relaxed);
    }
    fn note(&self, line: &str) {
        if let Ok(mut n) = self.notes.lock() {
            n.push(line.to_string());
        }
    }
    fn finish(&self) {
        self.finished
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}
