//! `bvip-netem`: packet loss and added latency on a network namespace's outgoing packets, in user
//! space, for the fault tests on kernels without the netem queueing discipline (`sch_netem`). The
//! test sends the packets to an NFQUEUE (`iptables -I OUTPUT -o eth0 -j NFQUEUE --queue-num N
//! --queue-bypass`, inside the namespace); this program, started in the same namespace (`nsenter
//! -n`), drops `--loss` of them (seeded) and lets the others go `--delay-ms` after they were queued,
//! in order, as netem's `delay 100ms loss 10%` would. It runs for `--for-s`, then lets every packet
//! it still holds go and prints what it did.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;

/// Packet loss and latency on an NFQUEUE, in user space.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The NFQUEUE number the iptables rule sends packets to.
    #[arg(long, default_value_t = 7)]
    queue: u16,
    /// Added latency, ms.
    #[arg(long, default_value_t = 100.0)]
    delay_ms: f64,
    /// Share of the packets dropped, 0..1.
    #[arg(long, default_value_t = 0.1)]
    loss: f64,
    /// How long to run, s.
    #[arg(long = "for-s", default_value_t = 20.0)]
    for_s: f64,
    /// Seed of the drops.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// SplitMix64: a seeded stream of uniform draws in [0, 1), enough for a drop decision.
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / (u64::MAX as f64 + 1.0)
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.loss),
        "--loss must be a share in 0..1, not {}",
        args.loss
    );
    for (name, value) in [("--delay-ms", args.delay_ms), ("--for-s", args.for_s)] {
        anyhow::ensure!(
            value.is_finite() && value >= 0.0,
            "{name} must be a number of at least 0, not {value}"
        );
    }
    let delay = Duration::from_secs_f64(args.delay_ms / 1e3);
    let q = args.queue;
    let mut queue = nfq::Queue::open().context("cannot open a netfilter queue socket (root?)")?;
    queue
        .bind(q)
        .with_context(|| format!("cannot bind NFQUEUE {q}"))?;
    // Only the metadata: the packets go back unchanged. A full queue lets packets through rather
    // than dropping more than asked; whole GSO packets, as the interface would send them.
    queue.set_copy_range(q, 0)?;
    queue.set_fail_open(q, true)?;
    queue.set_recv_gso(q, true)?;
    queue.set_queue_max_len(q, 8192)?;
    queue.set_nonblocking(true);
    let mut draws = Draws(args.seed);
    let mut held: VecDeque<(Instant, nfq::Message)> = VecDeque::new();
    let (mut seen, mut dropped) = (0u64, 0u64);
    let end = Instant::now() + Duration::from_secs_f64(args.for_s);
    eprintln!(
        "bvip-netem: queue {q}: dropping {:.0} % and delaying the rest {} ms for {} s",
        args.loss * 100.0,
        args.delay_ms,
        args.for_s
    );
    while Instant::now() < end {
        let mut got = false;
        match queue.recv() {
            Ok(mut msg) => {
                got = true;
                seen += 1;
                if draws.next() < args.loss {
                    msg.set_verdict(nfq::Verdict::Drop);
                    queue.verdict(msg)?;
                    dropped += 1;
                } else {
                    held.push_back((Instant::now() + delay, msg));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e).context("cannot read the queue"),
        }
        let now = Instant::now();
        while held.front().is_some_and(|(due, _)| *due <= now) {
            let (_, mut msg) = held.pop_front().expect("a held packet");
            msg.set_verdict(nfq::Verdict::Accept);
            queue.verdict(msg)?;
        }
        if !got {
            let until_due = held.front().map_or(Duration::from_millis(1), |(due, _)| {
                due.saturating_duration_since(now)
            });
            std::thread::sleep(until_due.min(Duration::from_millis(1)));
        }
    }
    for (_, mut msg) in held {
        msg.set_verdict(nfq::Verdict::Accept);
        queue.verdict(msg)?;
    }
    println!(
        "bvip-netem: {seen} packets, {dropped} dropped ({:.1} %), the others delayed {} ms",
        if seen > 0 {
            dropped as f64 * 100.0 / seen as f64
        } else {
            0.0
        },
        args.delay_ms
    );
    Ok(())
}
