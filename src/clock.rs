//! Time for everything above the protocol: one small trait with a wall-clock and a virtual
//! implementation, so the run loop, the virtual brick and the links read time the same way and
//! tests (and `--speed max`) run on simulated time.
//!
//! Times are [`Duration`]s since the clock was created. A virtual clock never sleeps:
//! `sleep_until` jumps forward.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A source of "now" and a way to wait for a deadline.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Time elapsed since the clock started.
    fn now(&self) -> Duration;
    /// Block (wall clock) or jump (virtual clock) until `deadline`; returns at once if it passed.
    fn sleep_until(&self, deadline: Duration);
    /// True when time only moves by `sleep_until` (simulation at full speed).
    fn is_virtual(&self) -> bool;
}

/// A clock shared by the loop, the link and the virtual brick.
pub type SharedClock = Arc<dyn Clock>;

/// Real time, from a monotonic [`Instant`].
#[derive(Debug)]
pub struct WallClock {
    start: Instant,
}

impl WallClock {
    /// A wall clock starting now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }

    /// A shared wall clock starting now.
    pub fn shared() -> SharedClock {
        Arc::new(Self::new())
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }

    fn sleep_until(&self, deadline: Duration) {
        let now = self.now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }

    fn is_virtual(&self) -> bool {
        false
    }
}

/// Simulated time in whole microseconds; only moves forward.
#[derive(Debug, Default)]
pub struct VirtualClock {
    now_us: AtomicU64,
}

impl VirtualClock {
    /// A virtual clock at t = 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// A shared virtual clock at t = 0.
    pub fn shared() -> SharedClock {
        Arc::new(Self::new())
    }

    /// Move time forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.now_us
            .fetch_add(d.as_micros() as u64, Ordering::SeqCst);
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Duration {
        Duration::from_micros(self.now_us.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, deadline: Duration) {
        self.now_us
            .fetch_max(deadline.as_micros() as u64, Ordering::SeqCst);
    }

    fn is_virtual(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_clock_jumps_and_never_goes_back() {
        let c = VirtualClock::new();
        c.sleep_until(Duration::from_millis(250));
        assert_eq!(c.now(), Duration::from_millis(250));
        c.sleep_until(Duration::from_millis(100));
        assert_eq!(c.now(), Duration::from_millis(250));
        c.advance(Duration::from_micros(5));
        assert_eq!(c.now(), Duration::from_micros(250_005));
    }
}
