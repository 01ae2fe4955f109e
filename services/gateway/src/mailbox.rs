//! The commands between the bus and the control thread: bounded, and an e-stop engage never lost.
//!
//! Velocity and leash commands are latest-wins, one slot each: the control loop takes everything every
//! tick (2 ms), so a newer command supersedes one not yet taken only when the loop is late, and a
//! stalled loop holds one command of each instead of a queue that grows with the stall. E-stops queue
//! in their order up to a bound; past it an engage is still taken (as one engage for all that did not
//! fit) and a reset is dropped: a lost reset leaves the robot stopped, never moving. Everything is
//! handed over in the order it arrived, and counted.

use std::collections::VecDeque;
use std::sync::Mutex;

use bvip_msgs as msgs;

use crate::control::Incoming;

/// E-stops a mailbox holds by default before it overflows: far more than an operator or a button
/// sends in a tick.
pub const DEFAULT_ESTOP_CAPACITY: usize = 64;

/// What became of a posted command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Posted {
    /// Waiting for the next tick.
    Queued,
    /// Waiting, in place of an older command of its kind that the loop had not taken.
    Superseded,
    /// An engage past the e-stop bound: it will be taken as one engage.
    EngageOverflowed,
    /// A reset past the e-stop bound: dropped (the robot stays stopped).
    ResetDropped,
}

/// Counts of a mailbox's lifetime.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MailboxCounts {
    /// Commands taken by the control loop.
    pub taken: u64,
    /// Velocity and leash commands replaced before the loop took them.
    pub superseded: u64,
    /// Engages past the bound, each taken as part of one engage.
    pub engages_overflowed: u64,
    /// Resets past the bound, dropped.
    pub resets_dropped: u64,
}

#[derive(Debug, Default)]
struct Inner {
    seq: u64,
    velocity: Option<(u64, msgs::VelocityCommand, u64)>,
    leash: Option<(u64, msgs::LeashCommand, u64)>,
    estops: VecDeque<(u64, msgs::EStop, u64)>,
    /// An engage that did not fit: its sequence number and arrival.
    overflowed_engage: Option<(u64, u64)>,
    counts: MailboxCounts,
}

/// The bounded hand-over of commands from the bus's tasks to the control thread.
#[derive(Debug)]
pub struct Mailbox {
    inner: Mutex<Inner>,
    estop_capacity: usize,
}

impl Default for Mailbox {
    fn default() -> Self {
        Self::new(DEFAULT_ESTOP_CAPACITY)
    }
}

impl Mailbox {
    /// A mailbox holding up to `estop_capacity` e-stops (at least one).
    pub fn new(estop_capacity: usize) -> Self {
        Self {
            inner: Mutex::new(Inner::default()),
            estop_capacity: estop_capacity.max(1),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A poisoned lock only means another thread panicked holding it; the data is whole.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Posts `incoming`, arrived at `at_ns`.
    pub fn post(&self, incoming: Incoming, at_ns: u64) -> Posted {
        let mut inner = self.lock();
        inner.seq += 1;
        let seq = inner.seq;
        match incoming {
            Incoming::Velocity(c) => {
                let old = inner.velocity.replace((seq, c, at_ns));
                inner.superseded(old.is_some())
            }
            Incoming::Leash(c) => {
                let old = inner.leash.replace((seq, c, at_ns));
                inner.superseded(old.is_some())
            }
            Incoming::EStop(e) => {
                if inner.estops.len() < self.estop_capacity {
                    inner.estops.push_back((seq, e, at_ns));
                    Posted::Queued
                } else if e.engage {
                    inner.counts.engages_overflowed += 1;
                    if inner.overflowed_engage.is_none() {
                        inner.overflowed_engage = Some((seq, at_ns));
                    }
                    Posted::EngageOverflowed
                } else {
                    inner.counts.resets_dropped += 1;
                    Posted::ResetDropped
                }
            }
        }
    }

    /// Appends to `out` everything posted since the last take, in the order it arrived.
    pub fn take(&self, out: &mut Vec<(Incoming, u64)>) {
        let mut inner = self.lock();
        let mut taken: Vec<(u64, Incoming, u64)> = Vec::new();
        if let Some((seq, c, at)) = inner.velocity.take() {
            taken.push((seq, Incoming::Velocity(c), at));
        }
        if let Some((seq, c, at)) = inner.leash.take() {
            taken.push((seq, Incoming::Leash(c), at));
        }
        taken.extend(
            inner
                .estops
                .drain(..)
                .map(|(seq, e, at)| (seq, Incoming::EStop(e), at)),
        );
        if let Some((seq, at)) = inner.overflowed_engage.take() {
            let engage = msgs::EStop {
                engage: true,
                reason: "e-stops arrived faster than the gateway takes them".into(),
                ..Default::default()
            };
            taken.push((seq, Incoming::EStop(engage), at));
        }
        taken.sort_by_key(|(seq, _, _)| *seq);
        inner.counts.taken += taken.len() as u64;
        out.extend(taken.into_iter().map(|(_, incoming, at)| (incoming, at)));
    }

    /// What it did so far.
    pub fn counts(&self) -> MailboxCounts {
        self.lock().counts
    }
}

impl Inner {
    fn superseded(&mut self, replaced: bool) -> Posted {
        if replaced {
            self.counts.superseded += 1;
            Posted::Superseded
        } else {
            Posted::Queued
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn velocity(vx: f64) -> Incoming {
        Incoming::Velocity(msgs::VelocityCommand {
            twist: Some(msgs::Twist2D {
                vx,
                ..Default::default()
            }),
            ..Default::default()
        })
    }

    fn estop(engage: bool) -> Incoming {
        Incoming::EStop(msgs::EStop {
            engage,
            reset: !engage,
            ..Default::default()
        })
    }

    fn kinds(taken: &[(Incoming, u64)]) -> Vec<String> {
        taken
            .iter()
            .map(|(i, at)| match i {
                Incoming::Velocity(c) => format!("v{}@{at}", c.twist.unwrap().vx),
                Incoming::Leash(_) => format!("l@{at}"),
                Incoming::EStop(e) if e.engage => format!("engage@{at}"),
                Incoming::EStop(_) => format!("reset@{at}"),
            })
            .collect()
    }

    #[test]
    fn the_newest_command_of_a_kind_wins_and_order_is_kept() {
        let m = Mailbox::new(4);
        assert_eq!(m.post(velocity(0.1), 1), Posted::Queued);
        assert_eq!(m.post(estop(true), 2), Posted::Queued);
        assert_eq!(m.post(velocity(0.2), 3), Posted::Superseded);
        assert_eq!(
            m.post(Incoming::Leash(msgs::LeashCommand::default()), 4),
            Posted::Queued
        );
        let mut out = Vec::new();
        m.take(&mut out);
        assert_eq!(kinds(&out), ["engage@2", "v0.2@3", "l@4"]);
        out.clear();
        m.take(&mut out);
        assert!(out.is_empty(), "taken once");
        let c = m.counts();
        assert_eq!((c.taken, c.superseded), (3, 1));
    }

    #[test]
    fn a_stalled_loop_holds_a_bounded_mailbox_and_never_loses_an_engage() {
        let m = Mailbox::new(3);
        // A flood while the loop is stalled: 10000 velocity commands, resets and engages.
        for k in 0..10_000u64 {
            let incoming = match k % 3 {
                0 => velocity(k as f64),
                1 => estop(false),
                _ => estop(true),
            };
            m.post(incoming, k);
        }
        let mut out = Vec::new();
        m.take(&mut out);
        // The first three e-stops, one engage for all that did not fit (at the first of them),
        // and the newest velocity command: in the order they arrived.
        assert_eq!(
            kinds(&out),
            ["reset@1", "engage@2", "reset@4", "engage@5", "v9999@9999"]
        );
        let c = m.counts();
        assert_eq!(c.superseded, 3333);
        assert_eq!(c.engages_overflowed + c.resets_dropped, 3333 + 3333 - 3);
        assert!(c.engages_overflowed > 0 && c.resets_dropped > 0);
    }
}
