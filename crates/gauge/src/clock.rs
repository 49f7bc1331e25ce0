//! Host time for timestamps: nanoseconds since the Unix epoch, injected so tests can pause time.

use std::time::{SystemTime, UNIX_EPOCH};

/// A source of host time, `u64` nanoseconds since the Unix epoch.
pub trait Clock: Send + Sync + 'static {
    /// Now, in ns since the Unix epoch.
    fn now_ns(&self) -> u64;
}

/// The system wall clock (what the other device drivers stamp with).
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ns(&self) -> u64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0)
    }
}

/// Tokio's clock anchored at a fixed epoch time: monotonic, and it follows paused test time
/// (`tokio::time::pause`, `start_paused = true`).
#[derive(Debug, Clone, Copy)]
pub struct TokioClock {
    origin: tokio::time::Instant,
    origin_ns: u64,
}

impl TokioClock {
    /// Anchor tokio's `Instant::now()` at `origin_ns`.
    pub fn starting_at(origin_ns: u64) -> Self {
        Self {
            origin: tokio::time::Instant::now(),
            origin_ns,
        }
    }

    /// Anchor at the current wall-clock time.
    pub fn new() -> Self {
        Self::starting_at(SystemClock.now_ns())
    }
}

impl Default for TokioClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for TokioClock {
    fn now_ns(&self) -> u64 {
        let elapsed = tokio::time::Instant::now().saturating_duration_since(self.origin);
        self.origin_ns
            .saturating_add(u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX))
    }
}
