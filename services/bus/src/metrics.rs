//! Counters of one bus session's traffic, readable at any time without locks.

use std::sync::atomic::{AtomicU64, Ordering};

/// Traffic counters of a [`Bus`](crate::Bus), shared by all its publishers and subscribers.
#[derive(Debug, Default)]
pub struct BusMetrics {
    published: AtomicU64,
    received: AtomicU64,
    decode_errors: AtomicU64,
}

/// A copy of the counters at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MetricsSnapshot {
    /// Messages published.
    pub published: u64,
    /// Messages received and decoded (including query requests and replies).
    pub received: u64,
    /// Payloads dropped because they did not decode as the expected type.
    pub decode_errors: u64,
}

impl BusMetrics {
    pub(crate) fn count_published(&self) {
        self.published.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn count_received(&self) {
        self.received.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn count_decode_error(&self) {
        self.decode_errors.fetch_add(1, Ordering::Relaxed);
    }

    /// The counters now.
    pub fn snapshot(&self) -> MetricsSnapshot {
        MetricsSnapshot {
            published: self.published.load(Ordering::Relaxed),
            received: self.received.load(Ordering::Relaxed),
            decode_errors: self.decode_errors.load(Ordering::Relaxed),
        }
    }
}

impl From<MetricsSnapshot> for bvip_msgs::BusCounters {
    fn from(s: MetricsSnapshot) -> Self {
        Self {
            published: s.published,
            received: s.received,
            decode_errors: s.decode_errors,
        }
    }
}
