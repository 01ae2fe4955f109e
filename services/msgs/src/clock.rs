//! The one clock stamps come from: `CLOCK_MONOTONIC` in nanoseconds.
//!
//! Monotonic time never jumps (NTP, manual changes), so ages and deadman timeouts computed from it are safe;
//! on one host it is shared by every process, so stamps of different services there are comparable.

use std::time::Duration;

/// Nanoseconds per second.
pub const NANOS_PER_SEC: u64 = 1_000_000_000;

/// Now, in ns on this host's monotonic clock.
pub fn monotonic_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    // Both fields are non-negative for CLOCK_MONOTONIC.
    ts.tv_sec as u64 * NANOS_PER_SEC + ts.tv_nsec as u64
}

/// Age of `stamp_ns` now, saturating at zero for stamps from the future (e.g. another host's clock).
pub fn age(stamp_ns: u64) -> Duration {
    Duration::from_nanos(monotonic_ns().saturating_sub(stamp_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_is_non_decreasing_and_advances() {
        let a = monotonic_ns();
        std::thread::sleep(Duration::from_millis(2));
        let b = monotonic_ns();
        assert!(b >= a + 1_000_000, "a={a} b={b}");
        assert!(age(a) >= Duration::from_millis(2));
        assert_eq!(age(u64::MAX), Duration::ZERO);
    }
}
