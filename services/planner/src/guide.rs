//! The guide's watch over the pair's progress: stall detection and the recovery ladder.
//!
//! Nav2's behaviour trees recover a robot alone (clear the costmap, spin, back up, wait); a guide must
//! recover a pair joined by a leash, so its recoveries act on what the pair is asked to do. The watch
//! measures progress as the decrease of the arc length left to the goal; when the pair has not made
//! `progress_m` of it for `stall_after_s`, it classifies the stall ([`Cause`]) and begins the next
//! recovery of the ladder — wait (no waypoints for `wait_s`: the robot stands, no pull), replan (a new path from
//! the person), re-lead (a new path from the person, led from `relead_lead_m`: the robot comes back
//! close in front of them) — each given `stall_after_s` without progress, and as the last resort
//! stops and says why. A person ahead of the robot along the path is not waited for: the robot no
//! longer leads, so the ladder begins at re-lead. Once the pair has made `recovered_m` since the
//! recovery began, the ladder starts again from the bottom. While the robot is out of reach (its link
//! down) the watch holds: an outage is nobody's stall. Pure: the planner core feeds it and does what it
//! says.

use bvip_msgs as msgs;
use bvip_types::InvalidSetting;
use serde::{Deserialize, Serialize};

/// The `[planner.guide]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuideConfig {
    /// Less progress along the path than this is none, m.
    pub progress_m: f64,
    /// No progress for this long is a stall, s; also the time each recovery is given.
    pub stall_after_s: f64,
    /// How long a wait gives no waypoints, s.
    pub wait_s: f64,
    /// The pair has recovered once it made this much progress since the recovery began, m.
    pub recovered_m: f64,
    /// The lead distance of a re-lead, m (the planner's `lead_m` otherwise).
    pub relead_lead_m: f64,
    /// A pull at or above this on a person who does not move is a blocked pull, N.
    pub blocked_tension_n: f64,
    /// A person slower than this is not moving, m/s.
    pub still_speed_mps: f64,
    /// The person is ahead of the robot when the robot's projection on the path is this far behind
    /// theirs, m.
    pub person_ahead_m: f64,
    /// No leash reading from the robot for this long means the robot is out of reach (its link is
    /// down): its deadman holds it, nobody can guide the pair, and the watch's clocks stand still
    /// until it is heard again, s.
    pub robot_silent_s: f64,
    /// After such an outage the watch holds on for this long once the robot is heard again: the loop
    /// needs it to resume (the link's sessions, the models' history, the first commands), s.
    pub rejoin_s: f64,
}

impl Default for GuideConfig {
    fn default() -> Self {
        Self {
            // As the run summary's stall: a person who moved less than this has not moved.
            progress_m: 0.5,
            // Setting off from rest, or a tight turn walked slowly, makes 0.5 m well within 5 s; four
            // recoveries of 5 s each end a hopeless stall within 20 s, and the first recovery comes
            // well within the 10 s a person should ever stand without one.
            stall_after_s: 5.0,
            wait_s: 2.0,
            recovered_m: 1.0,
            // The leash's shortest comfortable length is about 0.5 m: the robot just in front.
            relead_lead_m: 0.5,
            // As the MPC's release guard.
            blocked_tension_n: bvip_msgs::defaults::STRONG_PULL_N,
            still_speed_mps: bvip_msgs::defaults::STILL_SPEED_MPS,
            person_ahead_m: 0.2,
            // The gateway publishes the leash at its sensor rate (50 Hz) and brakes after 150 ms
            // without commands: half a second of silence is a link down, not jitter.
            robot_silent_s: 0.5,
            // The models refill their 1 s history after an input went stale, then the MPC commands
            // again; the robot accelerates for another half second or so.
            rejoin_s: 2.0,
        }
    }
}

impl GuideConfig {
    /// Refuses settings the watch cannot use, naming the key.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let positive = [
            ("planner.guide.progress_m", self.progress_m),
            ("planner.guide.stall_after_s", self.stall_after_s),
            ("planner.guide.recovered_m", self.recovered_m),
            ("planner.guide.blocked_tension_n", self.blocked_tension_n),
            ("planner.guide.still_speed_mps", self.still_speed_mps),
            ("planner.guide.robot_silent_s", self.robot_silent_s),
        ];
        let non_negative = [
            ("planner.guide.wait_s", self.wait_s),
            ("planner.guide.relead_lead_m", self.relead_lead_m),
            ("planner.guide.person_ahead_m", self.person_ahead_m),
            ("planner.guide.rejoin_s", self.rejoin_s),
        ];
        crate::require(&positive, &non_negative)?;
        if self.wait_s >= self.stall_after_s {
            return Err(InvalidSetting::new(
                "planner.guide.wait_s",
                self.wait_s,
                format!(
                    "must be shorter than planner.guide.stall_after_s ({} s): a wait is part of \
                     the time its recovery is given",
                    self.stall_after_s
                ),
            ));
        }
        Ok(())
    }
}

/// Why the pair stalled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// No progress, nothing more specific.
    NoProgress,
    /// The person is ahead of the robot along the path.
    PersonAhead,
    /// A strong pull does not move the person.
    BlockedPull,
}

impl Cause {
    fn message(self) -> msgs::StallCause {
        match self {
            Self::NoProgress => msgs::StallCause::NoProgress,
            Self::PersonAhead => msgs::StallCause::PersonAhead,
            Self::BlockedPull => msgs::StallCause::BlockedPull,
        }
    }

    fn words(self) -> &'static str {
        match self {
            Self::NoProgress => "no progress along the path",
            Self::PersonAhead => "the person ahead of the robot",
            Self::BlockedPull => "the person not moving under a strong pull",
        }
    }
}

/// A recovery, in ladder order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Recovery {
    /// No waypoints for a while: the robot stands, the leash gently taut.
    Wait,
    /// A new path from the person.
    Replan,
    /// A new path from the person, led from the re-lead distance.
    Relead,
    /// Give up on the goal.
    Stop,
}

impl Recovery {
    fn message(self) -> msgs::GuideRecovery {
        match self {
            Self::Wait => msgs::GuideRecovery::Wait,
            Self::Replan => msgs::GuideRecovery::Replan,
            Self::Relead => msgs::GuideRecovery::Relead,
            Self::Stop => msgs::GuideRecovery::Stop,
        }
    }

    fn next(self) -> Self {
        match self {
            Self::Wait => Self::Replan,
            Self::Replan => Self::Relead,
            Self::Relead | Self::Stop => Self::Stop,
        }
    }

    fn words(self) -> &'static str {
        match self {
            Self::Wait => "waiting without a pull",
            Self::Replan => "a new path from the person",
            Self::Relead => "re-leading from close in front on a new path",
            Self::Stop => "stopped",
        }
    }
}

/// What the pair looks like now, as the planner knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairNow {
    /// Now, s.
    pub now_s: f64,
    /// Arc length left from the person's projection to the goal, m.
    pub remaining_m: f64,
    /// Where the person is, m.
    pub person_m: (f64, f64),
    /// The person's speed, m/s.
    pub person_speed_mps: f64,
    /// How far the robot's projection on the path is ahead of the person's, m (negative: behind; none
    /// without a robot state).
    pub robot_lead_m: Option<f64>,
    /// The measured leash tension, N (none without a reading).
    pub tension_n: Option<f64>,
}

/// What the watch asks of the planner this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Go on as planned.
    Guide,
    /// Begin this recovery now (a replan or re-lead plans afresh from the person once).
    Begin(Recovery),
}

/// The watch's state for one goal.
#[derive(Debug, Clone)]
pub struct GuideWatch {
    config: GuideConfig,
    /// The least remaining arc length so far, where the person was and when it was last bettered by
    /// `progress_m`.
    best_remaining_m: Option<f64>,
    progress_at_m: (f64, f64),
    progress_at_s: f64,
    /// The recovery under way, its cause, when it began (or its path was made), and the remaining
    /// length then (none until the first tick on a new path).
    recovery: Option<(Recovery, Cause, f64, Option<f64>)>,
    /// The last cause and recovery, for the status once recovered or stopped.
    last: Option<(Recovery, Cause)>,
    arrived: bool,
    counts: Counts,
    /// The recoveries begun since the current stall was seen, in order: what a stop says it tried.
    tried: Vec<Recovery>,
    now_s: f64,
    remaining_m: f64,
    /// The last tick held (the robot out of reach).
    held: bool,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Counts {
    stalls: u64,
    waits: u64,
    replans: u64,
    releads: u64,
}

impl GuideWatch {
    /// A watch for a new goal.
    pub fn new(config: GuideConfig) -> Self {
        Self {
            config,
            best_remaining_m: None,
            progress_at_m: (0.0, 0.0),
            progress_at_s: 0.0,
            recovery: None,
            last: None,
            arrived: false,
            counts: Counts::default(),
            tried: Vec::new(),
            now_s: 0.0,
            remaining_m: 0.0,
            held: false,
        }
    }

    /// Forgets the progress so far (a new path measures its own remaining length) but keeps the
    /// ladder and the recovery's time: a replan is not progress.
    pub fn new_path(&mut self, now_s: f64) {
        self.best_remaining_m = None;
        self.progress_at_s = now_s;
        if let Some((.., at_m)) = &mut self.recovery {
            *at_m = None;
        }
    }

    /// The person reached the goal.
    pub fn arrive(&mut self) {
        self.arrived = true;
        self.recovery = None;
    }

    /// Whether the person has reached the goal (and not left it since).
    pub fn arrived(&self) -> bool {
        self.arrived
    }

    /// The person, taken to have arrived, is well away from the goal again (an estimate that passed
    /// through the goal's tolerance while the person stood short of it): the watch guides again, its
    /// progress measured afresh from `now_s`.
    pub fn depart(&mut self, now_s: f64) {
        self.arrived = false;
        self.best_remaining_m = None;
        self.progress_at_s = now_s;
    }

    /// The recovery under way, if any.
    pub fn recovery(&self) -> Option<Recovery> {
        self.recovery.map(|(r, ..)| r)
    }

    /// Whether the pair waits now (a wait's first `wait_s`): no waypoints, so the robot stands with
    /// the leash gently taut.
    pub fn waiting(&self) -> bool {
        matches!(self.recovery, Some((Recovery::Wait, _, since, _)) if self.now_s - since < self.config.wait_s)
    }

    /// Arc length left to the goal at the last tick, m.
    pub fn remaining_m(&self) -> f64 {
        self.remaining_m
    }

    /// Whether the guide gave up.
    pub fn stopped(&self) -> bool {
        self.recovery() == Some(Recovery::Stop)
    }

    /// The lead distance now, m, given the planner's usual one.
    pub fn lead_m(&self, usual_m: f64) -> f64 {
        if self.recovery() == Some(Recovery::Relead) {
            usual_m.min(self.config.relead_lead_m)
        } else {
            usual_m
        }
    }

    /// A tick with the robot out of reach (no word from it for `robot_silent_s`): the pair cannot be
    /// guided, so the time passes without counting against it — neither toward a stall nor out of a
    /// recovery's (or a wait's) time — until the next [`Self::update`].
    pub fn hold(&mut self, now_s: f64) {
        let dt = (now_s - self.now_s).max(0.0);
        self.now_s = now_s;
        self.held = true;
        self.progress_at_s += dt;
        if let Some((_, _, since, _)) = &mut self.recovery {
            *since += dt;
        }
    }

    /// One tick: the pair's state in, what to do out.
    pub fn update(&mut self, pair: &PairNow) -> Action {
        let c = self.config;
        self.now_s = pair.now_s;
        self.held = false;
        self.remaining_m = pair.remaining_m;
        if self.arrived || self.stopped() {
            return Action::Guide;
        }
        if self.best_remaining_m.is_none() {
            self.best_remaining_m = Some(pair.remaining_m);
            self.progress_at_m = pair.person_m;
            self.progress_at_s = pair.now_s;
        }
        let best = self.best_remaining_m.unwrap_or(pair.remaining_m);
        // Progress is the person's own: closer to the goal along the path and as far from where they
        // last progressed (the projection on a path can jump at a bend while the person stands).
        let (x0, y0) = self.progress_at_m;
        let moved_m = (pair.person_m.0 - x0).hypot(pair.person_m.1 - y0);
        if pair.remaining_m <= best - c.progress_m && moved_m >= c.progress_m {
            self.best_remaining_m = Some(pair.remaining_m);
            self.progress_at_m = pair.person_m;
            self.progress_at_s = pair.now_s;
        }
        if let Some((r, cause, since, at_m)) = &mut self.recovery {
            let (r, cause, since) = (*r, *cause, *since);
            let at_m = *at_m.get_or_insert(pair.remaining_m);
            if at_m - pair.remaining_m >= c.recovered_m {
                self.last = Some((r, cause));
                self.recovery = None;
                return Action::Guide;
            }
            // Progress gives a recovery more time; `recovered_m` of it ends the recovery.
            if pair.now_s - since.max(self.progress_at_s) < c.stall_after_s {
                return Action::Guide;
            }
            // This recovery had its time without bringing progress back: the next one.
            return self.begin(r.next(), cause, pair, Some(at_m));
        }
        if pair.now_s - self.progress_at_s < c.stall_after_s {
            return Action::Guide;
        }
        self.counts.stalls += 1;
        self.tried.clear();
        let cause = self.classify(pair);
        let first = if cause == Cause::PersonAhead {
            Recovery::Relead
        } else {
            Recovery::Wait
        };
        self.begin(first, cause, pair, Some(pair.remaining_m))
    }

    /// A recovery that could not be carried out (a replan with no path from the person): the next
    /// one at once.
    pub fn failed(&mut self, pair: &PairNow) -> Action {
        match self.recovery {
            Some((r, cause, _, at_m)) if r != Recovery::Stop => {
                self.begin(r.next(), cause, pair, at_m)
            }
            _ => Action::Guide,
        }
    }

    fn classify(&self, pair: &PairNow) -> Cause {
        let c = &self.config;
        if pair.robot_lead_m.is_some_and(|l| l < -c.person_ahead_m) {
            Cause::PersonAhead
        } else if pair.person_speed_mps < c.still_speed_mps
            && pair.tension_n.is_some_and(|f| f >= c.blocked_tension_n)
        {
            Cause::BlockedPull
        } else {
            Cause::NoProgress
        }
    }

    fn begin(&mut self, r: Recovery, cause: Cause, pair: &PairNow, at_m: Option<f64>) -> Action {
        match r {
            Recovery::Wait => self.counts.waits += 1,
            Recovery::Replan => self.counts.replans += 1,
            Recovery::Relead => self.counts.releads += 1,
            Recovery::Stop => {}
        }
        if r != Recovery::Stop {
            self.tried.push(r);
        }
        self.recovery = Some((r, cause, pair.now_s, at_m));
        self.last = Some((r, cause));
        Action::Begin(r)
    }

    /// The status for `status/guide` (header and goal id left to the caller).
    pub fn status(&self) -> msgs::GuideStatus {
        let mut s = msgs::GuideStatus {
            remaining_m: self.remaining_m(),
            since_progress_s: if self.best_remaining_m.is_some() {
                (self.now_s - self.progress_at_s).max(0.0)
            } else {
                0.0
            },
            stalls: self.counts.stalls,
            waits: self.counts.waits,
            replans: self.counts.replans,
            releads: self.counts.releads,
            ..Default::default()
        };
        if let Some((r, cause)) = self.last {
            s.set_recovery(r.message());
            s.set_cause(cause.message());
        }
        let state = if self.arrived {
            msgs::GuideState::Arrived
        } else {
            match self.recovery {
                Some((Recovery::Stop, cause, ..)) => {
                    let tried: Vec<&str> = self.tried.iter().map(|r| r.words()).collect();
                    let tried = match tried.split_last() {
                        Some((last, [])) => (*last).to_owned(),
                        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
                        None => "nothing".to_owned(),
                    };
                    s.detail = format!(
                        "stopped {:.1} m from the goal: {} for {:.0} s, and {tried} did not bring \
                         progress back; a new goal starts again",
                        self.remaining_m,
                        cause.words(),
                        self.config.stall_after_s
                    );
                    msgs::GuideState::Stopped
                }
                Some((r, cause, ..)) => {
                    s.detail = format!("{}: {}", cause.words(), r.words());
                    msgs::GuideState::Recovering
                }
                None => msgs::GuideState::Guiding,
            }
        };
        if self.held && state != msgs::GuideState::Stopped {
            let held = "the robot is out of reach (no leash reading): the watch holds";
            s.detail = if s.detail.is_empty() {
                held.to_owned()
            } else {
                format!("{}; {held}", s.detail)
            };
        }
        s.set_state(state);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(now_s: f64, remaining_m: f64) -> PairNow {
        PairNow {
            now_s,
            remaining_m,
            // On a straight path to the goal.
            person_m: (-remaining_m, 0.0),
            person_speed_mps: 0.0,
            robot_lead_m: Some(1.0),
            tension_n: Some(5.0),
        }
    }

    /// Runs the watch every 20 ms from `from_s` to `to_s` on the pair `at(t)`, returning the
    /// recoveries begun and when.
    fn run(
        w: &mut GuideWatch,
        from_s: f64,
        to_s: f64,
        mut at: impl FnMut(f64) -> PairNow,
    ) -> Vec<(f64, Recovery)> {
        let mut begun = Vec::new();
        for k in 0.. {
            // A hair past each tick, so that a limit that falls on one is not left to rounding.
            let t = from_s + k as f64 * 0.02 + 1e-9;
            if t >= to_s {
                break;
            }
            if let Action::Begin(r) = w.update(&at(t)) {
                begun.push((t, r));
            }
        }
        begun
    }

    #[test]
    fn an_outage_is_nobodys_stall_and_a_recovery_keeps_its_time_through_one() {
        let mut w = GuideWatch::new(GuideConfig::default());
        // Walking for 10 s, then the link down for 60 s (the robot held by its deadman, the person
        // still), then walking again: never a stall.
        let mut begun = run(&mut w, 0.0, 10.0, |t| pair(t, 40.0 - 0.5 * t));
        for k in 0..3000 {
            w.hold(10.0 + k as f64 * 0.02);
        }
        begun.extend(run(&mut w, 70.0, 80.0, |t| {
            pair(t, 35.0 - 0.5 * (t - 70.0))
        }));
        assert!(begun.is_empty(), "{begun:?}");
        assert_eq!(w.status().stalls, 0);
        w.hold(80.1);
        assert!(
            w.status().detail.contains("out of reach"),
            "{:?}",
            w.status()
        );

        // A stall, then an outage in the middle of its wait: the wait resumes where it was (its 2 s
        // counted on the pair's time only) and the ladder goes on from there, not from the outage.
        let mut w = GuideWatch::new(GuideConfig::default());
        let begun = run(&mut w, 0.0, 5.5, |t| pair(t, 40.0));
        assert_eq!(
            begun.iter().map(|b| b.1).collect::<Vec<_>>(),
            [Recovery::Wait]
        );
        let waited_from = begun[0].0;
        // 1 s of the wait, 30 s out of reach, then the rest.
        run(&mut w, 5.5, waited_from + 1.0, |t| pair(t, 40.0));
        assert!(w.waiting());
        for k in 0..1500 {
            w.hold(waited_from + 1.0 + k as f64 * 0.02);
        }
        let begun = run(&mut w, waited_from + 31.0, waited_from + 40.0, |t| {
            pair(t, 40.0)
        });
        assert!(w.waiting() || !begun.is_empty());
        // The next recovery (the replan) comes 5 s of the pair's time after the wait began, i.e. 35 s
        // of wall time with the 30 s outage.
        let replan = begun
            .iter()
            .find(|b| b.1 == Recovery::Replan)
            .expect("the ladder went on");
        assert!(
            (replan.0 - (waited_from + 35.0)).abs() < 0.05,
            "replan at {} s, the wait began at {waited_from} s",
            replan.0
        );
    }

    #[test]
    fn a_walking_pair_is_never_stalled() {
        let mut w = GuideWatch::new(GuideConfig::default());
        // 0.5 m/s, and a stop of 4 s at a door: under the 5 s a stall needs.
        let begun = run(&mut w, 0.0, 60.0, |t| {
            let walked = if t < 20.0 {
                0.5 * t
            } else if t < 24.0 {
                10.0
            } else {
                10.0 + 0.5 * (t - 24.0)
            };
            pair(t, 40.0 - walked)
        });
        assert!(begun.is_empty(), "{begun:?}");
        let s = w.status();
        assert_eq!(s.state(), msgs::GuideState::Guiding);
        assert_eq!(s.stalls, 0);
    }

    #[test]
    fn an_arrival_is_watched_no_more_until_the_person_departs() {
        let mut w = GuideWatch::new(GuideConfig::default());
        w.arrive();
        assert!(w.arrived());
        // Standing still long after arriving: no stall.
        assert!(run(&mut w, 0.0, 30.0, |t| pair(t, 1.2)).is_empty());
        // Taken to have arrived by mistake: once departed, standing still is a stall again.
        w.depart(30.0);
        assert!(!w.arrived());
        let begun = run(&mut w, 30.0, 40.0, |t| pair(t, 1.2));
        assert_eq!(
            begun.first().map(|b| b.1),
            Some(Recovery::Wait),
            "{begun:?}"
        );
        assert!((begun[0].0 - 35.0).abs() < 0.05, "{begun:?}");
    }

    #[test]
    fn a_pair_that_stays_stuck_climbs_the_ladder_to_a_stop_that_says_why() {
        let mut w = GuideWatch::new(GuideConfig::default());
        let begun = run(&mut w, 0.0, 40.0, |t| pair(t, 20.0 - 0.01 * t));
        let kinds: Vec<Recovery> = begun.iter().map(|b| b.1).collect();
        assert_eq!(
            kinds,
            [
                Recovery::Wait,
                Recovery::Replan,
                Recovery::Relead,
                Recovery::Stop
            ]
        );
        // Each recovery after the stall's 5 s, each given 5 s.
        for (i, (t, _)) in begun.iter().enumerate() {
            assert!((t - 5.0 * (i + 1) as f64).abs() < 0.05, "{begun:?}");
        }
        let s = w.status();
        assert_eq!(s.state(), msgs::GuideState::Stopped);
        assert_eq!(s.cause(), msgs::StallCause::NoProgress);
        assert!(
            s.detail.contains("stopped 19.")
                && s.detail.contains("no progress")
                && s.detail.contains(
                    "waiting without a pull, a new path from the person and re-leading from close \
                     in front on a new path did not bring progress back"
                ),
            "{}",
            s.detail
        );
        assert_eq!((s.stalls, s.waits, s.replans, s.releads), (1, 1, 1, 1));
        assert!(w.stopped());
    }

    #[test]
    fn the_wait_holds_only_its_time_and_progress_ends_the_recovery() {
        let mut w = GuideWatch::new(GuideConfig::default());
        let begun = run(&mut w, 0.0, 30.0, |t| {
            // Stuck for 6 s, then walking at 0.4 m/s.
            let walked = if t < 6.0 { 0.0 } else { 0.4 * (t - 6.0) };
            pair(t, 20.0 - walked)
        });
        assert_eq!(begun.len(), 1, "{begun:?}");
        assert_eq!(begun[0].1, Recovery::Wait);
        // Recovered after 1 m of progress: guiding again, the last recovery still said.
        let s = w.status();
        assert_eq!(s.state(), msgs::GuideState::Guiding);
        assert_eq!(s.recovery(), msgs::GuideRecovery::Wait);
        assert_eq!(s.stalls, 1);
        // The hold lasts wait_s from the wait's start (5 s), then the pull comes back.
        let mut w = GuideWatch::new(GuideConfig::default());
        let held: Vec<(f64, bool)> = (0..450)
            .map(|k| {
                let t = k as f64 * 0.02;
                w.update(&pair(t, 20.0));
                (t, w.waiting())
            })
            .collect();
        for (t, h) in held {
            if (t - 5.0).abs() > 0.03 && (t - 7.0).abs() > 0.03 {
                assert_eq!(h, (5.0..7.0).contains(&t), "at {t} s");
            }
        }
    }

    #[test]
    fn a_person_ahead_of_the_robot_is_re_led_first_and_a_hard_pull_is_named() {
        let mut w = GuideWatch::new(GuideConfig::default());
        let begun = run(&mut w, 0.0, 6.0, |t| PairNow {
            robot_lead_m: Some(-0.8),
            ..pair(t, 20.0)
        });
        assert_eq!(
            begun.iter().map(|b| b.1).collect::<Vec<_>>(),
            [Recovery::Relead]
        );
        assert_eq!(w.status().cause(), msgs::StallCause::PersonAhead);
        assert!((w.lead_m(1.2) - 0.5).abs() < 1e-12);
        // A re-lead that brings no progress is the last recovery: the stop names only what it tried.
        run(&mut w, 6.0, 12.0, |t| PairNow {
            robot_lead_m: Some(-0.8),
            ..pair(t, 20.0)
        });
        let s = w.status();
        assert_eq!(s.state(), msgs::GuideState::Stopped);
        assert!(
            s.detail.contains(
                "the person ahead of the robot for 5 s, and re-leading from close in front on a \
                 new path did not bring progress back"
            ),
            "{}",
            s.detail
        );
        let mut w = GuideWatch::new(GuideConfig::default());
        run(&mut w, 0.0, 6.0, |t| PairNow {
            tension_n: Some(15.0),
            ..pair(t, 20.0)
        });
        let s = w.status();
        assert_eq!(s.cause(), msgs::StallCause::BlockedPull);
        assert_eq!(s.state(), msgs::GuideState::Recovering);
        assert!(s.detail.contains("strong pull"), "{}", s.detail);
        assert!(w.waiting());
        assert!((w.lead_m(1.2) - 1.2).abs() < 1e-12);
    }

    #[test]
    fn a_replan_that_cannot_be_made_goes_on_up_the_ladder_and_a_new_path_is_not_progress() {
        let mut w = GuideWatch::new(GuideConfig::default());
        let begun = run(&mut w, 0.0, 10.05, |t| pair(t, 20.0));
        assert_eq!(begun.last().unwrap().1, Recovery::Replan);
        assert_eq!(w.failed(&pair(10.1, 20.0)), Action::Begin(Recovery::Relead));
        // A new path 3 m shorter (the replan cut a corner) is not progress; the re-lead keeps its time.
        w.new_path(10.1);
        assert_eq!(w.update(&pair(10.12, 17.0)), Action::Guide);
        let begun = run(&mut w, 10.14, 16.0, |t| pair(t, 17.0));
        assert_eq!(begun, [(begun[0].0, Recovery::Stop)]);
        assert!((begun[0].0 - 15.1).abs() < 0.05, "{begun:?}");
    }

    #[test]
    fn settings_that_cannot_work_are_refused_by_name() {
        for (bad, key) in [
            (
                GuideConfig {
                    stall_after_s: 0.0,
                    ..Default::default()
                },
                "planner.guide.stall_after_s",
            ),
            (
                GuideConfig {
                    wait_s: 6.0,
                    ..Default::default()
                },
                "planner.guide.wait_s",
            ),
            (
                GuideConfig {
                    relead_lead_m: f64::NAN,
                    ..Default::default()
                },
                "planner.guide.relead_lead_m",
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().key, key);
        }
        GuideConfig::default().validate().unwrap();
    }
}
