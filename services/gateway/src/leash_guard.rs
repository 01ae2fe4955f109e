//! The leash guard: a protective stop on what the leash measures, whatever the laptop commands. The
//! safety layer clamps the tension the laptop asks for; this watches the tension the person feels.
//!
//! - **Over-force**: the measured tension above `over_force_n` (F_max plus a margin) for
//!   `over_force_s` — the person is held or dragged harder than the guide may ever pull (the robot
//!   runs away from a person who stopped, the line caught on something).
//! - **Let go**: while the guide pulls (a target of at least `let_go_pull_n`), the line slack (below
//!   `let_go_tension_n`) for `let_go_s`, having gone slack at a guiding length (more than
//!   `let_go_min_length_m`) — the tension loop takes up an ordinary slack line in a fraction of that
//!   time, so a line that stays slack has nobody on its end: the person let go, or fell. A line that
//!   goes slack already at its shortest has the person crowding the robot instead.
//!
//! Either latches a protective stop in the safety layer (brake as for an e-stop, the leash at its hold
//! tension) until an e-stop reset: a person who let go must be found before the robot walks on.

use bvip_types::{InvalidSetting, LeashReading};
use serde::{Deserialize, Serialize};

/// The guard's thresholds. Defaults with reasons; SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeashGuardSettings {
    /// Whether the guard may stop the robot.
    pub enabled: bool,
    /// Over-force: measured tension above this, N (25: F_max's 20 N and a margin for the force
    /// sensor's noise and a pull's overshoot).
    pub over_force_n: f64,
    /// ...for this long, s (0.3: longer than a jerk of the gait).
    pub over_force_s: f64,
    /// Let go: the guide pulls with a target of at least this, N (3: well above the 1 N hold).
    pub let_go_pull_n: f64,
    /// ...and the measured tension stays below this, N (0.5: the force sensor's slack threshold)...
    pub let_go_tension_n: f64,
    /// ...for this long, s (1.5)...
    pub let_go_s: f64,
    /// ...having gone slack with more than this paid out, m (0.7: the leash's shortest 0.5 m and a
    /// margin). A line that goes slack when it is already this short has the person crowding the robot
    /// (a robot held back by its collision monitor, a person walking up to it), not gone.
    pub let_go_min_length_m: f64,
}

impl Default for LeashGuardSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            over_force_n: 25.0,
            over_force_s: 0.3,
            let_go_pull_n: 3.0,
            let_go_tension_n: 0.5,
            let_go_s: 1.5,
            let_go_min_length_m: 0.7,
        }
    }
}

impl LeashGuardSettings {
    /// Refuses thresholds the guard cannot use, naming the key under `table`
    /// (`gateway.leash_guard`); `max_tension_n` is the safety layer's F_max.
    pub fn validate(&self, table: &str, max_tension_n: f64) -> Result<(), InvalidSetting> {
        let key = |name: &str| format!("{table}.{name}");
        InvalidSetting::require_positive(
            table,
            &[
                ("over_force_s", self.over_force_s),
                ("let_go_pull_n", self.let_go_pull_n),
                ("let_go_tension_n", self.let_go_tension_n),
                ("let_go_s", self.let_go_s),
                ("let_go_min_length_m", self.let_go_min_length_m),
            ],
        )?;
        if !(self.over_force_n.is_finite() && self.over_force_n > max_tension_n) {
            return Err(InvalidSetting::new(
                key("over_force_n"),
                self.over_force_n,
                format!("must be above the highest tension, max_tension_n ({max_tension_n} N)"),
            ));
        }
        if self.let_go_tension_n >= self.let_go_pull_n {
            return Err(InvalidSetting::new(
                key("let_go_tension_n"),
                self.let_go_tension_n,
                format!("must be below let_go_pull_n ({} N)", self.let_go_pull_n),
            ));
        }
        Ok(())
    }
}

/// Why the guard stopped the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LeashAlarm {
    /// The measured tension stayed above the over-force threshold.
    OverForce {
        /// The highest tension measured meanwhile, N.
        peak_n: f64,
        /// For how long, s.
        for_s: f64,
    },
    /// The line stayed slack while the guide pulled.
    LetGo {
        /// For how long, s.
        for_s: f64,
    },
}

/// The guard's memory: since when each condition has held.
#[derive(Debug, Clone)]
pub struct LeashGuard {
    settings: LeashGuardSettings,
    over_since_ns: Option<u64>,
    peak_n: f64,
    /// Since when the line has been slack under a pull, and how long it was when it went slack.
    slack_since_ns: Option<(u64, f64)>,
}

impl LeashGuard {
    /// A guard with `settings`.
    pub fn new(settings: LeashGuardSettings) -> Self {
        Self {
            settings,
            over_since_ns: None,
            peak_n: 0.0,
            slack_since_ns: None,
        }
    }

    /// Judges the reading `leash` at `now_ns`, the tension loop's target being `target_n`; `guiding`
    /// is whether commands are being applied (a stopped robot holding the leash pulls nobody along).
    /// An alarm once a condition has lasted its time; the caller latches the stop.
    pub fn check(
        &mut self,
        leash: &LeashReading,
        target_n: f64,
        guiding: bool,
        now_ns: u64,
    ) -> Option<LeashAlarm> {
        let s = &self.settings;
        if !s.enabled || !leash.tension_n.is_finite() {
            return None;
        }
        let held_s =
            |since: Option<u64>| since.map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
        if leash.tension_n > s.over_force_n {
            if self.over_since_ns.is_none() {
                self.peak_n = 0.0;
            }
            self.over_since_ns.get_or_insert(now_ns);
            self.peak_n = self.peak_n.max(leash.tension_n);
        } else {
            self.over_since_ns = None;
        }
        if guiding && target_n >= s.let_go_pull_n && leash.tension_n < s.let_go_tension_n {
            self.slack_since_ns.get_or_insert((now_ns, leash.length_m));
        } else {
            self.slack_since_ns = None;
        }
        let over_s = held_s(self.over_since_ns);
        if self.over_since_ns.is_some() && over_s >= s.over_force_s {
            self.over_since_ns = None;
            return Some(LeashAlarm::OverForce {
                peak_n: self.peak_n,
                for_s: over_s,
            });
        }
        if let Some((since, length_m)) = self.slack_since_ns {
            let slack_s = held_s(Some(since));
            if slack_s >= s.let_go_s && length_m > s.let_go_min_length_m {
                self.slack_since_ns = None;
                return Some(LeashAlarm::LetGo { for_s: slack_s });
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn reading(tension_n: f64) -> LeashReading {
        LeashReading {
            tension_n,
            length_m: 1.0,
            ..Default::default()
        }
    }

    #[test]
    fn a_lasting_over_force_alarms_and_a_jerk_does_not() {
        let mut g = LeashGuard::new(LeashGuardSettings::default());
        // A 0.2 s jerk to 30 N: no alarm.
        for k in 0..100 {
            assert_eq!(g.check(&reading(30.0), 20.0, true, k * 2 * MS), None);
        }
        assert_eq!(g.check(&reading(10.0), 20.0, true, 200 * MS), None);
        // 26-31 N held for 0.3 s: an alarm with its peak.
        let mut alarm = None;
        for k in 0..200u64 {
            let t = 26.0 + (k % 6) as f64;
            alarm = alarm.or(g.check(&reading(t), 20.0, true, 1_000 * MS + k * 2 * MS));
        }
        match alarm {
            Some(LeashAlarm::OverForce { peak_n, for_s }) => {
                assert_eq!(peak_n, 31.0);
                assert!((0.3..0.31).contains(&for_s), "{for_s}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_line_slack_under_a_pull_alarms_and_a_held_stop_does_not() {
        let mut g = LeashGuard::new(LeashGuardSettings::default());
        // Slack under the 1 N hold (a stopped robot), or not guiding: never a let-go.
        for k in 0..2000 {
            assert_eq!(g.check(&reading(0.0), 1.0, true, k * 2 * MS), None);
            assert_eq!(g.check(&reading(0.0), 6.0, false, k * 2 * MS), None);
        }
        // A slack second under a 6 N pull that the loop takes up: none.
        for k in 0..500 {
            assert_eq!(
                g.check(&reading(0.1), 6.0, true, 10_000 * MS + k * 2 * MS),
                None
            );
        }
        assert_eq!(g.check(&reading(5.0), 6.0, true, 11_000 * MS), None);
        // Slack for 1.5 s under the pull, but gone slack at the leash's shortest: the person crowds the
        // robot, no alarm.
        let close = LeashReading {
            length_m: 0.5,
            ..reading(0.1)
        };
        for k in 0..1000u64 {
            assert_eq!(g.check(&close, 6.0, true, 15_000 * MS + k * 2 * MS), None);
        }
        assert_eq!(g.check(&reading(5.0), 6.0, true, 18_000 * MS), None);
        // Slack for 1.5 s under the pull at a guiding length: let go.
        let mut alarm = None;
        for k in 0..1000u64 {
            alarm = alarm.or(g.check(&reading(0.1), 6.0, true, 20_000 * MS + k * 2 * MS));
        }
        assert!(
            matches!(alarm, Some(LeashAlarm::LetGo { for_s }) if (1.5..1.51).contains(&for_s)),
            "{alarm:?}"
        );
    }

    #[test]
    fn bad_thresholds_are_named() {
        let s = LeashGuardSettings {
            over_force_n: 15.0,
            ..Default::default()
        };
        assert_eq!(
            s.validate("gateway.leash_guard", 20.0).unwrap_err().key,
            "gateway.leash_guard.over_force_n"
        );
        let s = LeashGuardSettings {
            let_go_s: f64::NAN,
            ..Default::default()
        };
        assert_eq!(
            s.validate("gateway.leash_guard", 20.0).unwrap_err().key,
            "gateway.leash_guard.let_go_s"
        );
        assert!(
            LeashGuardSettings::default()
                .validate("gateway.leash_guard", 20.0)
                .is_ok()
        );
    }
}
