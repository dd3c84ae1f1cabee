//! The server's one clock: every module that needs the time (the ingest's clock window, the
//! service's "today", the live streams' heartbeat, configuration and audit times) reads it through
//! [`Clock`], injected at the composition root, so a test can hold or move time.

use std::sync::Arc;

/// Wall-clock time, injected so tests can hold it.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Unix time in milliseconds.
    fn now_ms(&self) -> i64;
}

/// The system clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ms(&self) -> i64 {
        proto::clock::now_ms()
    }
}

/// The clock a server uses when nobody injected one.
pub fn system() -> Arc<dyn Clock> {
    Arc::new(SystemClock)
}
