//! Filling in [`Header`](crate::Header)s: one stamper per publisher keeps the sequence numbers.

use crate::{Header, clock};

/// The oldest sensor stamp behind a message, ns: its own stamp for raw sensor data (whose
/// `source_stamp_ns` is 0), else the source it carries.
pub fn source_stamp_ns(header: &Header) -> u64 {
    if header.source_stamp_ns == 0 {
        header.stamp_ns
    } else {
        header.source_stamp_ns
    }
}

/// Makes the headers of one publisher: fixed robot id and frame, monotonic stamps, sequence numbers from 1.
#[derive(Debug, Clone)]
pub struct HeaderStamper {
    robot_id: String,
    frame_id: String,
    sender_id: String,
    next_seq: u64,
}

impl HeaderStamper {
    /// A stamper for messages of `robot_id` expressed in `frame_id`.
    pub fn new(robot_id: impl Into<String>, frame_id: impl Into<String>) -> Self {
        Self {
            robot_id: robot_id.into(),
            frame_id: frame_id.into(),
            sender_id: String::new(),
            next_seq: 1,
        }
    }

    /// The same stamper, naming `sender_id` as the publisher in every header (a command's commander).
    pub fn with_sender(mut self, sender_id: impl Into<String>) -> Self {
        self.sender_id = sender_id.into();
        self
    }

    /// The next header, stamped now.
    pub fn stamp(&mut self) -> Header {
        self.stamp_at(clock::monotonic_ns())
    }

    /// The next header, stamped `stamp_ns` on this host's monotonic clock (e.g. the time of the sensor
    /// sample it carries), and that stamp on the wall clock (meaningless for a simulated clock, as
    /// `bvip eval`'s, which publishes nothing).
    pub fn stamp_at(&mut self, stamp_ns: u64) -> Header {
        let seq = self.next_seq;
        self.next_seq += 1;
        Header {
            robot_id: self.robot_id.clone(),
            stamp_ns,
            seq,
            frame_id: self.frame_id.clone(),
            source_stamp_ns: 0,
            sender_id: self.sender_id.clone(),
            utc_stamp_ns: clock::utc_of_monotonic_ns(stamp_ns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_starts_at_one_and_increments() {
        let mut s = HeaderStamper::new("guide1", "map");
        let a = s.stamp();
        let b = s.stamp_at(42);
        assert_eq!((a.seq, b.seq), (1, 2));
        assert_eq!(b.stamp_ns, 42);
        assert_eq!(a.robot_id, "guide1");
        assert_eq!(a.frame_id, "map");
        assert!(a.stamp_ns > 0);
    }
}
