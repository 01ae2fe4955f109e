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

/// Now, in ns since the Unix epoch on this host's wall clock (UTC); 0 before 1970.
pub fn utc_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Realtime);
    if ts.tv_sec < 0 {
        return 0;
    }
    ts.tv_sec as u64 * NANOS_PER_SEC + ts.tv_nsec as u64
}

/// `stamp_ns` of this host's monotonic clock on its wall clock, ns since the Unix epoch: the wall
/// clock now, less the monotonic time since the stamp (or plus its lead, for a stamp ahead).
pub fn utc_of_monotonic_ns(stamp_ns: u64) -> u64 {
    let (mono, utc) = (monotonic_ns(), utc_ns());
    if stamp_ns <= mono {
        utc.saturating_sub(mono - stamp_ns)
    } else {
        utc.saturating_add(stamp_ns - mono)
    }
}

/// Age of `stamp_ns` now, saturating at zero for stamps from the future (e.g. another host's clock).
pub fn age(stamp_ns: u64) -> Duration {
    Duration::from_nanos(monotonic_ns().saturating_sub(stamp_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_monotonic_stamp_maps_onto_the_wall_clock() {
        let now = monotonic_ns();
        let utc = utc_of_monotonic_ns(now);
        let wall = utc_ns();
        // Taken within a millisecond of each other, on a wall clock past 2020.
        assert!(
            utc <= wall && wall - utc < 1_000_000,
            "utc={utc} wall={wall}"
        );
        assert!(utc > 1_577_836_800 * NANOS_PER_SEC);
        let earlier = utc_of_monotonic_ns(now - 2 * NANOS_PER_SEC);
        assert!((utc - earlier).abs_diff(2 * NANOS_PER_SEC) < 1_000_000);
    }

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
