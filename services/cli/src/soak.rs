//! The figures of `bvip soak`, a long run of the whole loop: what each sample holds (every process's
//! memory and CPU, the bus's message rates, the control latency), how they are read from `/proc`, and
//! the verdict against the soak's targets. No Zenoh and no processes here: the command samples, this
//! judges.

use std::collections::BTreeMap;

use bvip_bench::summarize;

/// A process's figures over one sampling window.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProcessSample {
    /// The service's (or the router's) name.
    pub name: String,
    /// Its process id at the end of the window (a restarted service has a new one).
    pub pid: u32,
    /// Resident set size at the end of the window, KiB.
    pub rss_kib: u64,
    /// CPU time over the window as a share of one core (1.0 = one core busy all the window).
    pub cpu_share: Option<f64>,
}

/// One sampling window of a soak.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// End of the window, s since the soak's goals began.
    pub t_s: f64,
    /// Every process of the loop.
    pub processes: Vec<ProcessSample>,
    /// Messages heard per second on each watched topic over the window.
    pub rates_hz: BTreeMap<String, f64>,
    /// Gateway sensor sample → velocity command back at the gateway over the window, p50, ms.
    pub control_latency_p50_ms: Option<f64>,
    /// Its 99th percentile, ms.
    pub control_latency_p99_ms: Option<f64>,
    /// Commands it was measured on.
    pub control_latency_samples: usize,
    /// Legs ended by the end of the window.
    pub legs: u64,
    /// Of those, the legs whose goal the person reached.
    pub reached: u64,
    /// The window's control latencies, for the verdict (not written: the summary above is).
    #[serde(skip)]
    pub control_latencies_ms: Vec<f64>,
}

/// The soak's targets: memory that does not grow once warm, and latency that does not drift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// The share of the run that warms up (10 min of an hour): memory is compared from its end to the
    /// run's end, and latency of the first such span against the last.
    pub warmup_fraction: f64,
    /// Largest RSS growth of a process from the end of the warm-up to the end, as a fraction.
    pub rss_growth_max: f64,
    /// Largest ratio of the control latency p99 in the last span to that in the first.
    pub latency_p99_ratio_max: f64,
    /// Runs shorter than this are reported but not judged: a few minutes say nothing of a leak.
    pub min_judged_s: f64,
}

impl Default for Targets {
    fn default() -> Self {
        Self {
            warmup_fraction: 1.0 / 6.0,
            rss_growth_max: 0.05,
            latency_p99_ratio_max: 1.5,
            min_judged_s: 1800.0,
        }
    }
}

/// One process's memory from the end of the warm-up to the end of the run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RssGrowth {
    /// The process.
    pub name: String,
    /// RSS at the first sample at or after the warm-up, KiB.
    pub from_kib: u64,
    /// RSS at the last sample, KiB.
    pub to_kib: u64,
    /// (to − from) / from.
    pub growth: f64,
    /// The same process (pid) at both samples: a restart in between makes the growth meaningless.
    pub same_process: bool,
    /// Within the target (and the same process).
    pub pass: bool,
}

/// The verdict of a soak.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verdict {
    /// The run was long enough to be judged ([`Targets::min_judged_s`]).
    pub judged: bool,
    /// Memory of every process.
    pub rss: Vec<RssGrowth>,
    /// Control latency p99 in the first span, ms.
    pub latency_first_p99_ms: Option<f64>,
    /// Control latency p99 in the last span, ms.
    pub latency_last_p99_ms: Option<f64>,
    /// Their ratio (last / first).
    pub latency_p99_ratio: Option<f64>,
    /// Every target met (false when not judged).
    pub pass: bool,
    /// What failed, or why nothing was judged, in words.
    pub findings: Vec<String>,
}

/// The verdict on `samples` (in time order) of a run of `duration_s`.
pub fn judge(samples: &[Sample], duration_s: f64, targets: &Targets) -> Verdict {
    let mut findings = Vec::new();
    let warm_s = duration_s * targets.warmup_fraction;
    let mut rss = Vec::new();
    if let (Some(from), Some(last)) = (samples.iter().find(|s| s.t_s >= warm_s), samples.last()) {
        for p in &from.processes {
            let Some(q) = last.processes.iter().find(|q| q.name == p.name) else {
                findings.push(format!("{} is missing from the last sample", p.name));
                continue;
            };
            let growth = (q.rss_kib as f64 - p.rss_kib as f64) / (p.rss_kib.max(1) as f64);
            let same_process = p.pid == q.pid;
            let pass = same_process && growth < targets.rss_growth_max;
            if !same_process {
                findings.push(format!(
                    "{} was restarted between {:.0} s and {:.0} s: its memory is not comparable",
                    p.name, from.t_s, last.t_s
                ));
            } else if !pass {
                findings.push(format!(
                    "{} grew {:.1} % ({} → {} KiB) from {:.0} s to {:.0} s (target under {:.0} %)",
                    p.name,
                    growth * 100.0,
                    p.rss_kib,
                    q.rss_kib,
                    from.t_s,
                    last.t_s,
                    targets.rss_growth_max * 100.0
                ));
            }
            rss.push(RssGrowth {
                name: p.name.clone(),
                from_kib: p.rss_kib,
                to_kib: q.rss_kib,
                growth,
                same_process,
                pass,
            });
        }
    } else {
        findings.push("no sample after the warm-up".into());
    }
    let pooled = |keep: &dyn Fn(&Sample) -> bool| -> Option<f64> {
        let all: Vec<f64> = samples
            .iter()
            .filter(|s| keep(s))
            .flat_map(|s| s.control_latencies_ms.iter().copied())
            .collect();
        summarize(&all).map(|s| s.p99)
    };
    // A window belongs to the first span when it ends within it, to the last when it ends after the
    // last span began.
    let first = pooled(&|s| s.t_s <= warm_s + 1e-9);
    let last = pooled(&|s| s.t_s > duration_s - warm_s + 1e-9);
    let ratio = match (first, last) {
        (Some(f), Some(l)) if f > 0.0 => Some(l / f),
        _ => None,
    };
    match ratio {
        Some(r) if r > targets.latency_p99_ratio_max => findings.push(format!(
            "control latency p99 {:.1} ms in the last {:.0} s against {:.1} ms in the first: {r:.2}× \
             (target at most {:.1}×)",
            last.unwrap_or(f64::NAN),
            warm_s,
            first.unwrap_or(f64::NAN),
            targets.latency_p99_ratio_max
        )),
        Some(_) => {}
        None => findings.push("no control latency in the first or the last span".into()),
    }
    let judged = duration_s >= targets.min_judged_s;
    if !judged {
        findings.insert(
            0,
            format!(
                "a run of {duration_s:.0} s is too short to judge (at least {:.0} s): figures only",
                targets.min_judged_s
            ),
        );
    }
    let met = rss.iter().all(|r| r.pass)
        && !rss.is_empty()
        && ratio.is_some_and(|r| r <= targets.latency_p99_ratio_max);
    Verdict {
        judged,
        rss,
        latency_first_p99_ms: first,
        latency_last_p99_ms: last,
        latency_p99_ratio: ratio,
        pass: judged && met,
        findings,
    }
}

/// The resident set size in `/proc/<pid>/status` text, KiB.
pub fn rss_kib(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// User plus system CPU time in `/proc/<pid>/stat` text, clock ticks. The command name (field 2) may
/// hold spaces and parentheses, so the fields are counted from its last `)`.
pub fn cpu_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the name: state is field 3, utime 14 and stime 15 (1-based, proc(5)).
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// A process's memory and CPU counter now, from `/proc`; `None` when it is gone.
pub fn read_process(pid: u32) -> Option<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    Some((rss_kib(&status)?, cpu_ticks(&stat)?))
}

/// Clock ticks per second of `/proc`'s CPU times.
pub fn ticks_per_s() -> f64 {
    rustix::param::clock_ticks_per_second() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_s: f64, rss: &[(&str, u32, u64)], latencies_ms: &[f64]) -> Sample {
        Sample {
            t_s,
            processes: rss
                .iter()
                .map(|&(name, pid, rss_kib)| ProcessSample {
                    name: name.into(),
                    pid,
                    rss_kib,
                    cpu_share: None,
                })
                .collect(),
            rates_hz: BTreeMap::new(),
            control_latency_p50_ms: None,
            control_latency_p99_ms: None,
            control_latency_samples: latencies_ms.len(),
            legs: 0,
            reached: 0,
            control_latencies_ms: latencies_ms.to_vec(),
        }
    }

    #[test]
    fn proc_text_gives_rss_and_cpu_ticks() {
        let status = "Name:\tbvip-mpc\nVmPeak:\t  900 kB\nVmRSS:\t   51234 kB\nThreads:\t4\n";
        assert_eq!(rss_kib(status), Some(51234));
        assert_eq!(rss_kib("Name:\tx\n"), None);
        // A name with a space and a parenthesis: fields are counted from the last ')'.
        let stat = "4242 (bvip (x) y) S 1 2 3 4 5 6 7 8 9 10 120 35 0 0 20 0 4 0 100";
        assert_eq!(cpu_ticks(stat), Some(155));
        assert_eq!(cpu_ticks("4242 (short) S 1 2"), None);
        let me = std::process::id();
        let (rss, _) = read_process(me).expect("this process is in /proc");
        assert!(rss > 0);
    }

    #[test]
    fn a_steady_hour_passes_and_growth_or_drift_fails_by_name() {
        let t = Targets::default();
        let steady: Vec<Sample> = (1..=60)
            .map(|m| {
                sample(
                    m as f64 * 60.0,
                    &[("gateway", 10, 40_000 + m), ("mpc", 11, 90_000)],
                    &[5.0, 6.0, 7.0],
                )
            })
            .collect();
        let v = judge(&steady, 3600.0, &t);
        assert!(v.judged && v.pass, "{v:?}");
        assert_eq!(v.rss.len(), 2);
        assert_eq!(v.latency_p99_ratio, Some(1.0));

        // The mpc leaks 10 % from minute 10 on.
        let mut leaking = steady.clone();
        leaking.last_mut().unwrap().processes[1].rss_kib = 99_000;
        let v = judge(&leaking, 3600.0, &t);
        assert!(!v.pass);
        assert!(
            v.findings.iter().any(|f| f.starts_with("mpc grew 10.0 %")),
            "{v:?}"
        );

        // Latency doubles in the last ten minutes.
        let mut drifting = steady.clone();
        for s in drifting.iter_mut().skip(50) {
            s.control_latencies_ms = vec![12.0, 14.0];
        }
        let v = judge(&drifting, 3600.0, &t);
        assert!(!v.pass);
        assert_eq!(v.latency_p99_ratio, Some(2.0));

        // A restart between the compared samples is not a pass.
        let mut restarted = steady.clone();
        restarted.last_mut().unwrap().processes[0].pid = 99;
        let v = judge(&restarted, 3600.0, &t);
        assert!(!v.pass && !v.rss[0].same_process);

        // Two minutes: figures, no verdict.
        let v = judge(&steady[..2], 120.0, &t);
        assert!(!v.judged && !v.pass);
        assert!(v.findings[0].contains("too short"));
    }
}
