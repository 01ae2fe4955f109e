//! `cargo bench --bench bus_latency`: publish-to-receive latency and throughput between two processes on
//! loopback, for the typed bus and, in the same run and over the same two sessions, for raw Zenoh.
//!
//! The parent process listens on tcp/127.0.0.1 and spawns itself as the echo process, which connects to
//! it (peer mode, multicast scouting off). The parent publishes pings of a `LeashState`-sized message; the
//! echo process answers each with a pong carrying its receive time. Both processes read the same
//! `CLOCK_MONOTONIC`, so the one-way latency is `receive stamp - send stamp`.
//!
//! - 50 Hz: one ping every 20 ms, in alternating blocks of typed and raw, 500 samples each.
//! - flat out: the next ping as soon as the previous pong is back, 5000 samples each.
//! - throughput: 64 pings in flight, completed round trips per second over 3 s.
//!
//! Env: `BUS_LATENCY_EXPRESS=0` turns express (unbatched) sending off for both variants.

use std::time::{Duration, Instant};

use bvip_bench::{Report, Summary, summarize};
use bvip_bus::{Bus, BusConfig, Role, Topic};
use bvip_msgs::{LeashState, clock::monotonic_ns};
use prost::Message;
use zenoh::bytes::ZBytes;
use zenoh::qos::{CongestionControl, Priority};

const ROLE_ENV: &str = "BUS_LATENCY_ROLE";
const ENDPOINT_ENV: &str = "BUS_LATENCY_ENDPOINT";
const EXPRESS_ENV: &str = "BUS_LATENCY_EXPRESS";
const ROBOT: &str = "bench";

const TYPED_PING: Topic<LeashState> = Topic::new("bench/typed/ping", &[Role::Mpc]);
const TYPED_PONG: Topic<LeashState> = Topic::new("bench/typed/pong", &[Role::Gateway]);
const RAW_PING: &str = "bvip/bench/bench/raw/ping";
const RAW_PONG: &str = "bvip/bench/bench/raw/pong";

const RATE_SAMPLES: usize = 500;
const RATE_BLOCK: usize = 100;
const FLAT_SAMPLES: usize = 5000;
const THROUGHPUT_WINDOW: usize = 64;
const THROUGHPUT_TIME: Duration = Duration::from_secs(3);
const PONG_TIMEOUT: Duration = Duration::from_secs(1);

/// A LeashState as the gateway would publish it: the size the raw payload is padded to.
fn leash(seq: u64, stamp_ns: u64, source_stamp_ns: u64) -> LeashState {
    LeashState {
        header: Some(bvip_msgs::Header {
            robot_id: "guide1".into(),
            stamp_ns,
            seq,
            frame_id: "base_link".into(),
            source_stamp_ns,
            sender_id: String::new(),
            utc_stamp_ns: 0,
        }),
        tension_n: 7.25,
        length_m: 1.125,
        yaw_rad: -0.31,
        pitch_rad: -0.52,
        motor_current_a: 1.7,
        slack: false,
        length_rate_mps: 0.042,
        direction_yaw_rate_radps: -0.113,
    }
}

fn payload_len() -> usize {
    leash(1, monotonic_ns(), monotonic_ns()).encoded_len()
}

/// Raw payload: seq, send stamp, receive stamp (little endian), zero-padded to the typed size.
fn raw_payload(seq: u64, t0: u64, t1: u64, len: usize) -> Vec<u8> {
    let mut v = Vec::with_capacity(len.max(24));
    v.extend_from_slice(&seq.to_le_bytes());
    v.extend_from_slice(&t0.to_le_bytes());
    v.extend_from_slice(&t1.to_le_bytes());
    v.resize(len.max(24), 0);
    v
}

fn raw_fields(bytes: &[u8]) -> Option<(u64, u64, u64)> {
    let word = |i: usize| {
        Some(u64::from_le_bytes(
            bytes.get(i * 8..i * 8 + 8)?.try_into().ok()?,
        ))
    };
    Some((word(0)?, word(1)?, word(2)?))
}

fn express() -> bool {
    std::env::var(EXPRESS_ENV).map(|v| v != "0").unwrap_or(true)
}

fn config(connect: Vec<String>, listen: Vec<String>) -> BusConfig {
    BusConfig {
        express: express(),
        ..BusConfig::local(ROBOT, connect, listen)
    }
}

/// The raw publisher gets the QoS the typed bus gives control topics, so only the typing differs.
async fn raw_publisher(bus: &Bus, key: &'static str) -> zenoh::pubsub::Publisher<'static> {
    bus.session()
        .declare_publisher(key)
        .priority(Priority::InteractiveHigh)
        .congestion_control(CongestionControl::Drop)
        .express(express())
        .await
        .expect("raw publisher")
}

async fn echo(endpoint: String) {
    let bus = Bus::open(&config(vec![endpoint], vec![]))
        .await
        .expect("echo session");
    let len = payload_len();
    let typed_in = bus.subscriber(TYPED_PING).await.unwrap();
    let typed_out = bus.publisher(TYPED_PONG).await.unwrap();
    let raw_in = bus.session().declare_subscriber(RAW_PING).await.unwrap();
    let raw_out = raw_publisher(&bus, RAW_PONG).await;
    let typed = async {
        while let Ok(r) = typed_in.recv().await {
            let t1 = monotonic_ns();
            let h = r.message.header.unwrap_or_default();
            typed_out.put(&leash(h.seq, h.stamp_ns, t1)).await.unwrap();
        }
    };
    let raw = async {
        while let Ok(sample) = raw_in.recv_async().await {
            let t1 = monotonic_ns();
            if let Some((seq, t0, _)) = raw_fields(&sample.payload().to_bytes()) {
                raw_out
                    .put(ZBytes::from(raw_payload(seq, t0, t1, len)))
                    .await
                    .unwrap();
            }
        }
    };
    tokio::join!(typed, raw);
}

/// One variant's link as seen from the parent: send a ping, wait for its pong.
trait Link {
    async fn ping(&self, seq: u64);
    /// The next pong: (seq, send stamp, echo receive stamp, parent receive stamp).
    async fn pong(&self) -> Option<(u64, u64, u64, u64)>;
}

struct TypedLink {
    out: bvip_bus::Publisher<LeashState>,
    inp: bvip_bus::Subscriber<LeashState>,
}

impl Link for TypedLink {
    async fn ping(&self, seq: u64) {
        self.out.put(&leash(seq, monotonic_ns(), 0)).await.unwrap();
    }
    async fn pong(&self) -> Option<(u64, u64, u64, u64)> {
        let r = tokio::time::timeout(PONG_TIMEOUT, self.inp.recv())
            .await
            .ok()?
            .ok()?;
        let t2 = monotonic_ns();
        let h = r.message.header?;
        Some((h.seq, h.stamp_ns, h.source_stamp_ns, t2))
    }
}

struct RawLink {
    out: zenoh::pubsub::Publisher<'static>,
    inp: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    len: usize,
}

impl Link for RawLink {
    async fn ping(&self, seq: u64) {
        let bytes = raw_payload(seq, monotonic_ns(), 0, self.len);
        self.out.put(ZBytes::from(bytes)).await.unwrap();
    }
    async fn pong(&self) -> Option<(u64, u64, u64, u64)> {
        let s = tokio::time::timeout(PONG_TIMEOUT, self.inp.recv_async())
            .await
            .ok()?
            .ok()?;
        let t2 = monotonic_ns();
        let (seq, t0, t1) = raw_fields(&s.payload().to_bytes())?;
        Some((seq, t0, t1, t2))
    }
}

#[derive(Default)]
struct Latencies {
    one_way_us: Vec<f64>,
    round_trip_us: Vec<f64>,
    lost: u64,
}

/// One ping, waiting for its own pong (stale pongs of lost pings are skipped).
async fn one_sample(link: &impl Link, seq: u64, into: &mut Latencies) {
    link.ping(seq).await;
    loop {
        match link.pong().await {
            Some((s, t0, t1, t2)) if s == seq => {
                into.one_way_us.push(t1.saturating_sub(t0) as f64 / 1e3);
                into.round_trip_us.push(t2.saturating_sub(t0) as f64 / 1e3);
                return;
            }
            Some(_) => continue,
            None => {
                into.lost += 1;
                return;
            }
        }
    }
}

/// Pings with `THROUGHPUT_WINDOW` in flight for `THROUGHPUT_TIME`; round trips completed per second.
async fn throughput(link: &impl Link, seq: &mut u64) -> f64 {
    for _ in 0..THROUGHPUT_WINDOW {
        *seq += 1;
        link.ping(*seq).await;
    }
    let started = Instant::now();
    let mut done = 0u64;
    while started.elapsed() < THROUGHPUT_TIME {
        if link.pong().await.is_some() {
            done += 1;
        }
        // One new ping per pong (or per timeout, for a ping lost under load) keeps the window full.
        *seq += 1;
        link.ping(*seq).await;
    }
    let rate = done as f64 / started.elapsed().as_secs_f64();
    // Drain what is still in flight so the next phase starts clean.
    while tokio::time::timeout(Duration::from_millis(200), link.pong())
        .await
        .is_ok_and(|p| p.is_some())
    {}
    rate
}

fn print_row(label: &str, typed: &Summary, raw: &Summary) {
    println!(
        "{label:<24} typed p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>9.1} µs | raw p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>9.1} µs | ratio p50 {:.2} p99 {:.2}",
        typed.p50,
        typed.p99,
        typed.max,
        raw.p50,
        raw.p99,
        raw.max,
        typed.p50 / raw.p50,
        typed.p99 / raw.p99
    );
}

/// The target: the typed bus adds at most 20 % or 30 µs (whichever is larger) to raw Zenoh.
fn within_target(typed: f64, raw: f64) -> bool {
    typed - raw <= (0.2 * raw).max(30.0)
}

fn record(report: &mut Report, regime: &str, typed: &Latencies, raw: &Latencies) {
    let t = summarize(&typed.one_way_us).expect("typed samples");
    let r = summarize(&raw.one_way_us).expect("raw samples");
    print_row(&format!("{regime} one-way"), &t, &r);
    let trt = summarize(&typed.round_trip_us).expect("typed samples");
    let rrt = summarize(&raw.round_trip_us).expect("raw samples");
    print_row(&format!("{regime} round trip"), &trt, &rrt);
    report.set_summary(&format!("typed_{regime}_one_way_us"), &t);
    report.set_summary(&format!("raw_{regime}_one_way_us"), &r);
    report.set_summary(&format!("typed_{regime}_round_trip_us"), &trt);
    report.set_summary(&format!("raw_{regime}_round_trip_us"), &rrt);
    report.set(&format!("ratio_{regime}_one_way_p50"), t.p50 / r.p50);
    report.set(&format!("ratio_{regime}_one_way_p99"), t.p99 / r.p99);
    report.set(&format!("typed_{regime}_lost"), typed.lost);
    report.set(&format!("raw_{regime}_lost"), raw.lost);
    let met = within_target(t.p50, r.p50) && within_target(t.p99, r.p99);
    report.set(&format!("target_{regime}_met"), met);
    println!("{regime}: target (typed ≤ raw + max(20 %, 30 µs) at p50 and p99) met: {met}");
}

async fn parent() {
    let endpoint = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
    };
    let bus = Bus::open(&config(vec![], vec![endpoint.clone()]))
        .await
        .expect("parent session");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .env(ROLE_ENV, "echo")
        .env(ENDPOINT_ENV, &endpoint)
        .spawn()
        .expect("spawn the echo process");

    let len = payload_len();
    let typed = TypedLink {
        out: bus.publisher(TYPED_PING).await.unwrap(),
        inp: bus.subscriber(TYPED_PONG).await.unwrap(),
    };
    let raw = RawLink {
        out: raw_publisher(&bus, RAW_PING).await,
        inp: bus.session().declare_subscriber(RAW_PONG).await.unwrap(),
        len,
    };
    assert!(
        typed
            .out
            .wait_for_subscribers(Duration::from_secs(20))
            .await,
        "the echo process did not subscribe"
    );
    let mut seq = 0u64;
    // Warm up both paths (connection, route caches) before measuring.
    let mut warm = Latencies::default();
    for _ in 0..300 {
        seq += 1;
        one_sample(&typed, seq, &mut warm).await;
        seq += 1;
        one_sample(&raw, seq, &mut warm).await;
    }
    anyhow_ensure(warm.one_way_us.len() > 500, "the echo process answers");

    println!(
        "bus_latency: LeashState-sized payload of {len} bytes, two processes over {endpoint}, express = {}",
        express()
    );
    let mut report = Report::new("bus_latency");
    report.set("payload_bytes", len as u64);
    report.set("express", express());

    // 50 Hz, alternating blocks.
    let (mut t50, mut r50) = (Latencies::default(), Latencies::default());
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    for block in 0..(2 * RATE_SAMPLES / RATE_BLOCK) {
        for _ in 0..RATE_BLOCK {
            tick.tick().await;
            seq += 1;
            if block % 2 == 0 {
                one_sample(&typed, seq, &mut t50).await;
            } else {
                one_sample(&raw, seq, &mut r50).await;
            }
        }
    }
    record(&mut report, "50hz", &t50, &r50);

    // Flat out, alternating blocks.
    let (mut tf, mut rf) = (Latencies::default(), Latencies::default());
    for block in 0..(2 * FLAT_SAMPLES / 500) {
        for _ in 0..500 {
            seq += 1;
            if block % 2 == 0 {
                one_sample(&typed, seq, &mut tf).await;
            } else {
                one_sample(&raw, seq, &mut rf).await;
            }
        }
    }
    record(&mut report, "flat", &tf, &rf);

    let typed_rate = throughput(&typed, &mut seq).await;
    let raw_rate = throughput(&raw, &mut seq).await;
    println!(
        "throughput ({THROUGHPUT_WINDOW} in flight) typed {typed_rate:>9.0} round trips/s | raw {raw_rate:>9.0} round trips/s | ratio {:.2}",
        typed_rate / raw_rate
    );
    report.set("typed_throughput_round_trips_per_s", typed_rate);
    report.set("raw_throughput_round_trips_per_s", raw_rate);
    report.set("ratio_throughput", typed_rate / raw_rate);

    let path = report.write().expect("write the report");
    println!("wrote {}", path.display());
    let _ = child.kill();
    let _ = child.wait();
}

fn anyhow_ensure(ok: bool, what: &str) {
    assert!(ok, "bus_latency: expected that {what}");
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument from `cargo bench -- NAME` is accepted and ignored.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    if std::env::var(ROLE_ENV).as_deref() == Ok("echo") {
        let endpoint = std::env::var(ENDPOINT_ENV).expect("endpoint of the parent");
        runtime.block_on(echo(endpoint));
    } else {
        runtime.block_on(parent());
    }
}
