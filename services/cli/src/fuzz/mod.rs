//! A mutation fuzzer for everything that reads untrusted bytes: every bus decoder with the core behind
//! it, the map readers (ROS YAML, PGM, PNG; MovingAI), the models' sidecar JSON and the services' TOML
//! configurations ([`targets`]). No bus and no coverage instrumentation, so it runs on stable Rust in
//! the test suite and in `cargo bench --bench fuzz`.
//!
//! Each target starts from real seeds (files as the project writes them, messages taken from a
//! simulated walk) and feeds mutants of them: bit and byte flips, the special values of the wire
//! formats (NaN, infinities, huge varints and sizes, little-endian extremes), chunks deleted,
//! duplicated or spliced from another input, and for text formats numbers swapped for `nan`, `1e400`
//! or `-1` and stray brackets and quotes. An input the target accepts joins the corpus, so later
//! mutants reach past the first checks. A run is deterministic for its seed.
//!
//! What counts as a finding: a panic (caught, with its message), a property the target checks
//! failing (a gateway command past its limits, a non-finite number published), or an input that
//! takes longer than [`HANG_S`] (timed again alone before it counts, as the machine is shared).

pub mod targets;

use std::cell::RefCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Once;
use std::time::Instant;

/// An input taking longer than this is a hang, s.
pub const HANG_S: f64 = 0.1;
/// The longest input a mutation may make, bytes (maps and models' sidecars are far smaller).
pub const MAX_INPUT_BYTES: usize = 256 * 1024;
/// The corpus grows to this many inputs; later accepted inputs replace a random one.
const CORPUS_CAP: usize = 256;

/// What a target made of an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Parsed and used.
    Accepted,
    /// Refused with an error, as bad input must be.
    Refused,
}

/// One target: a parser or a core behind a decoder.
pub trait Target {
    /// Its name, `area.what` (`map.pgm`, `bus.gateway`).
    fn name(&self) -> &'static str;
    /// Real inputs to start from.
    fn seeds(&self) -> Vec<Vec<u8>>;
    /// Feeds one input. `Err` is a property the target checks that failed (not a refusal).
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String>;
    /// True for text formats: the text mutations apply.
    fn is_text(&self) -> bool {
        false
    }
    /// Repairs what the format checks before anything else (a PNG chunk's CRC), so mutants get
    /// past it.
    fn fixup(&self, _input: &mut Vec<u8>) {}
    /// Starts its state afresh (cores with state; after a panic, and every so often).
    fn reset(&mut self) {}
}

/// What went wrong on one input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FindingKind {
    /// It panicked.
    Panic,
    /// A checked property failed.
    Violation,
    /// It took longer than [`HANG_S`].
    Hang,
}

/// A finding, with the input that gives it.
#[derive(Debug, Clone)]
pub struct Finding {
    /// What.
    pub kind: FindingKind,
    /// The panic's message, the property's or the time taken.
    pub message: String,
    /// The input.
    pub input: Vec<u8>,
    /// Inputs fed since the target last started afresh, this one included: a target with state
    /// may need them all (the same seed gives them again).
    pub since_reset: u64,
}

/// A run's account.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// The target's name.
    pub target: String,
    /// Inputs fed.
    pub inputs: u64,
    /// Of them, accepted.
    pub accepted: u64,
    /// Of them, refused.
    pub refused: u64,
    /// What went wrong (the first [`MAX_FINDINGS`] kept).
    pub findings: Vec<Finding>,
    /// Findings in all.
    pub finding_count: u64,
    /// The slowest input, s.
    pub slowest_s: f64,
    /// Wall time of the run, s.
    pub elapsed_s: f64,
    /// Inputs in the corpus at the end.
    pub corpus: usize,
}

/// Findings kept with their inputs per run.
pub const MAX_FINDINGS: usize = 20;

/// How to run.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Inputs to feed (the seeds first).
    pub inputs: u64,
    /// The random seed.
    pub seed: u64,
    /// Reset the target every this many inputs (0: only after a panic).
    pub reset_every: u64,
}

/// SplitMix64: small, fast and deterministic; a fuzzer needs no better.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    /// One of `items`.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Doubles whose bytes break careless readers.
const SPECIAL_F64: [f64; 10] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    -0.0,
    f64::MAX,
    f64::MIN,
    f64::MIN_POSITIVE,
    5e-324,
    1e18,
    -1.0,
];
/// 32-bit values at the edges.
const SPECIAL_U32: [u32; 8] = [
    0,
    1,
    0x7f,
    0xff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
];
/// Bytes at the edges.
const SPECIAL_U8: [u8; 6] = [0, 1, 0x7f, 0x80, 0xfe, 0xff];
/// Tokens a number in a text format is swapped for.
const SPECIAL_TOKENS: [&str; 16] = [
    "nan",
    "NaN",
    ".nan",
    "inf",
    "-inf",
    ".inf",
    "-1",
    "0",
    "-0",
    "1e400",
    "1e-400",
    "18446744073709551616",
    "4294967296",
    "99999999999999999999999",
    "0x10",
    "",
];
/// Text that breaks structure.
const STRUCTURAL: [&str; 20] = [
    "[", "]", "{", "}", ":", ",", "\"", "'", "\n", "#", "=", "-", " ", "\t", "\r\n", "~", "null",
    "true", "[[", "\u{feff}",
];

/// A mutant of `corpus[i]` (with `other` for splices), `1..=16` mutations stacked.
pub fn mutate(rng: &mut Rng, input: &[u8], other: &[u8], text: bool) -> Vec<u8> {
    let mut out = input.to_vec();
    let n = 1 << rng.below(5);
    for _ in 0..n {
        mutate_once(rng, &mut out, other, text);
    }
    out.truncate(MAX_INPUT_BYTES);
    out
}

fn mutate_once(rng: &mut Rng, out: &mut Vec<u8>, other: &[u8], text: bool) {
    let ops = if text { 14 } else { 11 };
    let len = out.len();
    match rng.below(ops) {
        0 if len > 0 => {
            let i = rng.below(len);
            out[i] ^= 1 << rng.below(8);
        }
        1 if len > 0 => {
            let i = rng.below(len);
            out[i] = rng.next_u64() as u8;
        }
        2 if len > 0 => {
            let i = rng.below(len);
            out[i] = *rng.pick(&SPECIAL_U8);
        }
        3 if len >= 4 => {
            let i = rng.below(len - 3);
            out[i..i + 4].copy_from_slice(&rng.pick(&SPECIAL_U32).to_le_bytes());
        }
        4 if len >= 8 => {
            // Protobuf doubles are little-endian; so are the 16-bit PGM's neighbours after a shift.
            let i = rng.below(len - 7);
            out[i..i + 8].copy_from_slice(&rng.pick(&SPECIAL_F64).to_le_bytes());
        }
        5 => {
            // The longest varint (2^64 - 1) or an over-long one: sizes and lengths that overflow.
            let i = rng.below(len + 1);
            let long = if rng.below(2) == 0 { 10 } else { 11 };
            let mut v = vec![0xff; long - 1];
            v.push(0x01);
            out.splice(i..i, v);
        }
        6 if len > 0 => {
            let i = rng.below(len);
            let n = 1 + rng.below((len - i).min(64));
            out.drain(i..i + n);
        }
        7 if len > 0 => {
            let i = rng.below(len);
            let n = 1 + rng.below((len - i).min(64));
            let chunk = out[i..i + n].to_vec();
            let at = rng.below(len + 1);
            out.splice(at..at, chunk);
        }
        8 => {
            let i = rng.below(len + 1);
            let n = 1 + rng.below(8);
            let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            out.splice(i..i, bytes);
        }
        9 if !other.is_empty() => {
            let cut = rng.below(len + 1);
            let from = rng.below(other.len());
            out.truncate(cut);
            out.extend_from_slice(&other[from..]);
        }
        10 if len > 0 => {
            out.truncate(rng.below(len));
        }
        11 => replace_number(rng, out),
        12 => {
            let i = text_boundary(rng, out);
            let s = rng.pick(&STRUCTURAL).as_bytes().to_vec();
            out.splice(i..i, s);
        }
        13 => {
            // A whole line duplicated or dropped: repeated keys, missing keys.
            let lines: Vec<&[u8]> = out.split_inclusive(|&b| b == b'\n').collect();
            if !lines.is_empty() {
                let i = rng.below(lines.len());
                let mut rebuilt: Vec<u8> = Vec::with_capacity(out.len() + 64);
                let dup = rng.below(2) == 0;
                for (j, l) in lines.iter().enumerate() {
                    if j != i || dup {
                        rebuilt.extend_from_slice(l);
                    }
                    if j == i && dup {
                        rebuilt.extend_from_slice(l);
                    }
                }
                *out = rebuilt;
            }
        }
        _ => {
            let i = rng.below(len + 1);
            out.insert(i, rng.next_u64() as u8);
        }
    }
}

/// A position in `out` that does not split a UTF-8 character.
fn text_boundary(rng: &mut Rng, out: &[u8]) -> usize {
    let mut i = rng.below(out.len() + 1);
    while i < out.len() && (out[i] & 0xc0) == 0x80 {
        i += 1;
    }
    i
}

/// Swaps one number of a text for a special token.
fn replace_number(rng: &mut Rng, out: &mut Vec<u8>) {
    let is_num = |b: u8| b.is_ascii_digit() || b == b'.';
    let starts: Vec<usize> = (0..out.len())
        .filter(|&i| is_num(out[i]) && (i == 0 || !is_num(out[i - 1])))
        .collect();
    if starts.is_empty() {
        return;
    }
    let start = *rng.pick(&starts);
    let mut end = start;
    while end < out.len() && (is_num(out[end]) || matches!(out[end], b'e' | b'E' | b'+' | b'-')) {
        end += 1;
    }
    let token = rng.pick(&SPECIAL_TOKENS).as_bytes().to_vec();
    out.splice(start..end, token);
}

thread_local! {
    /// Set while this thread feeds an input: its panics are findings, not reports on stderr.
    static CAPTURING: RefCell<Option<String>> = const { RefCell::new(None) };
}

static HOOK: Once = Once::new();

/// Installs (once) a panic hook that keeps the message of a panic raised while a fuzzed input is
/// fed, and leaves every other panic to the hook before it.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let captured = CAPTURING.with(|c| {
                let mut c = c.borrow_mut();
                match c.as_mut() {
                    Some(slot) => {
                        *slot = info.to_string();
                        true
                    }
                    None => false,
                }
            });
            if !captured {
                previous(info);
            }
        }));
    });
}

/// Feeds `input`, catching a panic: `(outcome, seconds)`.
fn feed(target: &mut dyn Target, input: &[u8]) -> (Result<Result<Verdict, String>, String>, f64) {
    CAPTURING.with(|c| *c.borrow_mut() = Some(String::new()));
    let started = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(|| target.run(input)));
    let took_s = started.elapsed().as_secs_f64();
    let message = CAPTURING
        .with(|c| c.borrow_mut().take())
        .unwrap_or_default();
    (outcome.map_err(|_| message), took_s)
}

/// Fuzzes `target` for `options.inputs` inputs; `progress` is told the count every 1024 inputs.
pub fn run(target: &mut dyn Target, options: &Options, progress: &mut dyn FnMut(u64)) -> Report {
    install_hook();
    let started = Instant::now();
    let mut rng = Rng::new(options.seed);
    let mut corpus = target.seeds();
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let seeds = corpus.len() as u64;
    let mut report = Report {
        target: target.name().to_owned(),
        ..Report::default()
    };
    let record = |report: &mut Report, kind, message, input: &[u8], since_reset| {
        report.finding_count += 1;
        if report.findings.len() < MAX_FINDINGS {
            report.findings.push(Finding {
                kind,
                message,
                input: input.to_vec(),
                since_reset,
            });
        }
    };
    let mut since_reset = 0;
    for n in 0..options.inputs {
        if options.reset_every > 0 && since_reset >= options.reset_every {
            target.reset();
            since_reset = 0;
        }
        let input = if n < seeds {
            corpus[n as usize].clone()
        } else {
            let a = rng.below(corpus.len());
            let b = rng.below(corpus.len());
            let mut m = mutate(&mut rng, &corpus[a], &corpus[b], target.is_text());
            target.fixup(&mut m);
            m
        };
        let (outcome, took_s) = feed(target, &input);
        report.inputs += 1;
        since_reset += 1;
        match outcome {
            Ok(Ok(verdict)) => {
                if verdict == Verdict::Accepted {
                    report.accepted += 1;
                    if n >= seeds {
                        if corpus.len() < CORPUS_CAP {
                            corpus.push(input.clone());
                        } else {
                            let i = rng.below(corpus.len());
                            corpus[i] = input.clone();
                        }
                    }
                } else {
                    report.refused += 1;
                }
            }
            // After a finding the state is suspect: start afresh, so that findings do not cascade.
            Ok(Err(violation)) => {
                record(
                    &mut report,
                    FindingKind::Violation,
                    violation,
                    &input,
                    since_reset,
                );
                target.reset();
                since_reset = 0;
            }
            Err(panic) => {
                record(&mut report, FindingKind::Panic, panic, &input, since_reset);
                target.reset();
                since_reset = 0;
            }
        }
        if took_s > HANG_S {
            // The machine is shared: an input is slow only if it is slow again (its best of three).
            let again = (0..3)
                .map(|_| feed(target, &input).1)
                .fold(f64::INFINITY, f64::min);
            if again > HANG_S {
                record(
                    &mut report,
                    FindingKind::Hang,
                    format!("{again:.3} s (first {took_s:.3} s)"),
                    &input,
                    since_reset,
                );
            }
            report.slowest_s = report.slowest_s.max(again);
        } else {
            report.slowest_s = report.slowest_s.max(took_s);
        }
        if (n + 1) % 1024 == 0 {
            progress(n + 1);
        }
    }
    report.elapsed_s = started.elapsed().as_secs_f64();
    report.corpus = corpus.len();
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A parser with a planted bug, to show the engine finds what it should.
    struct Planted {
        fed: u64,
    }

    impl Target for Planted {
        fn name(&self) -> &'static str {
            "test.planted"
        }
        fn seeds(&self) -> Vec<Vec<u8>> {
            vec![b"size 12\n".to_vec()]
        }
        fn is_text(&self) -> bool {
            true
        }
        fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
            self.fed += 1;
            let text = std::str::from_utf8(input).map_err(|_| "not utf-8".to_string());
            let Ok(text) = text else {
                return Ok(Verdict::Refused);
            };
            let Some(v) = text.trim().strip_prefix("size ") else {
                return Ok(Verdict::Refused);
            };
            match v.parse::<f64>() {
                // The bug: NaN gets through to an index.
                Ok(x) if x.is_nan() => panic!("planted: index from NaN"),
                Ok(x) if x < 0.0 => Err(format!("negative size {x} accepted")),
                Ok(_) => Ok(Verdict::Accepted),
                Err(_) => Ok(Verdict::Refused),
            }
        }
    }

    #[test]
    fn finds_a_planted_panic_and_violation_and_is_deterministic() {
        let options = Options {
            inputs: 20_000,
            seed: 7,
            reset_every: 0,
        };
        let mut t = Planted { fed: 0 };
        let a = run(&mut t, &options, &mut |_| {});
        assert_eq!(a.inputs, 20_000);
        assert!(t.fed >= 20_000);
        let kinds: Vec<_> = a.findings.iter().map(|f| f.kind.clone()).collect();
        assert!(kinds.contains(&FindingKind::Panic), "{a:?}");
        assert!(kinds.contains(&FindingKind::Violation), "{a:?}");
        let panic = a
            .findings
            .iter()
            .find(|f| f.kind == FindingKind::Panic)
            .unwrap();
        assert!(panic.message.contains("planted"), "{}", panic.message);
        let b = run(&mut Planted { fed: 0 }, &options, &mut |_| {});
        assert_eq!(
            (a.accepted, a.refused, a.finding_count),
            (b.accepted, b.refused, b.finding_count)
        );
        // The panic hook is back to normal outside a fed input.
        assert!(catch_unwind(|| panic!("outside")).is_err());
    }

    #[test]
    fn mutants_stay_bounded_and_numbers_are_swapped_whole() {
        let mut rng = Rng::new(1);
        let seed = "résolution: 0.05\n".as_bytes();
        for _ in 0..5000 {
            let m = mutate(&mut rng, seed, seed, true);
            assert!(m.len() <= MAX_INPUT_BYTES);
        }
        // `1.5e-3` goes as one token: what is left of it is never a dangling exponent.
        for seed in 0..200 {
            let mut out = b"x: 1.5e-3 y".to_vec();
            replace_number(&mut Rng::new(seed), &mut out);
            let text = String::from_utf8(out).unwrap();
            assert!(text.starts_with("x: ") && text.ends_with(" y"), "{text}");
            assert!(!text.contains("e-3"), "{text}");
        }
    }
}
