//! When a control period runs: as soon as a fresh sensor sample has arrived (the robot's state, the
//! person's and the leash's since the previous period: a period planned on two new states and the
//! previous leash would carry that leash's older stamp), so the commands answer the newest sample instead of
//! waiting for a free-running timer (that wait alone averaged half a period of control latency); and at
//! the latest one period and a half after the previous one, so a late or lost sample never stalls the
//! commands the gateway's deadman watches.

/// The period trigger, on the caller's clock (s).
#[derive(Debug, Clone)]
pub struct PeriodTrigger {
    period_s: f64,
    last_s: Option<f64>,
    fresh_robot: bool,
    fresh_human: bool,
    fresh_leash: bool,
}

/// The latest a period waits for fresh samples, in periods.
pub const MAX_WAIT_PERIODS: f64 = 1.5;
/// The soonest a period follows the previous one, in periods: a burst of samples (the bus catching up)
/// runs one period, not several.
pub const MIN_GAP_PERIODS: f64 = 0.5;

impl PeriodTrigger {
    /// A trigger for control periods of `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            last_s: None,
            fresh_robot: false,
            fresh_human: false,
            fresh_leash: false,
        }
    }

    /// A robot state arrived.
    pub fn on_robot(&mut self) {
        self.fresh_robot = true;
    }

    /// A person state arrived.
    pub fn on_human(&mut self) {
        self.fresh_human = true;
    }

    /// A leash state arrived.
    pub fn on_leash(&mut self) {
        self.fresh_leash = true;
    }

    fn fresh(&self) -> bool {
        self.fresh_robot && self.fresh_human && self.fresh_leash
    }

    /// The latest time the next period may start, s.
    pub fn deadline_s(&self) -> f64 {
        self.last_s
            .map_or(0.0, |t| t + MAX_WAIT_PERIODS * self.period_s)
    }

    /// Whether a period is due at `now_s`: fresh samples of all three (and not right after the
    /// previous period), or the deadline passed.
    pub fn due(&self, now_s: f64) -> bool {
        let Some(last) = self.last_s else {
            return self.fresh();
        };
        let gap = now_s - last;
        (self.fresh() && gap >= MIN_GAP_PERIODS * self.period_s) || now_s >= self.deadline_s()
    }

    /// A period ran at `now_s`.
    pub fn ran(&mut self, now_s: f64) {
        self.last_s = Some(now_s);
        self.fresh_robot = false;
        self.fresh_human = false;
        self.fresh_leash = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_period_runs_when_all_three_states_are_fresh() {
        let mut t = PeriodTrigger::new(0.02);
        assert!(!t.due(0.0));
        t.on_robot();
        t.on_leash();
        assert!(
            !t.due(0.0),
            "the person's state of the same sample is still on its way"
        );
        t.on_human();
        assert!(t.due(0.0));
        t.ran(0.0);
        assert!(!t.due(0.005));
        t.on_robot();
        t.on_human();
        assert!(
            !t.due(0.019),
            "the leash of this sample is still on its way"
        );
        t.on_leash();
        // Fresh, but too soon after the previous period: a burst runs one period.
        assert!(!t.due(0.005));
        assert!(t.due(0.019));
    }

    #[test]
    fn without_samples_a_period_still_runs_at_the_deadline() {
        let mut t = PeriodTrigger::new(0.02);
        t.ran(1.0);
        assert!(!t.due(1.029));
        assert!((t.deadline_s() - 1.03).abs() < 1e-12);
        assert!(t.due(1.03));
        // Before the first period, nothing runs until samples come: there is nothing to plan on.
        let fresh = PeriodTrigger::new(0.02);
        assert!(!fresh.due(100.0));
    }
}
