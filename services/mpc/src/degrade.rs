//! Gentle degradation on a slow machine: shorter horizons when the periods overrun.
//!
//! A period whose work (its own and the preparation it used) outlasts the sample interval T makes the
//! commands lag their samples, and on a busy machine that happens to many periods in a row. The models'
//! rollouts, which are most of the work, grow with the horizon, so when more than `overrun_share` of
//! the last `window_periods` solved periods overran, the MPC plans over the next level's shorter
//! horizons (the human and the robot planner's, by `horizon_scales`; the blocks stay, so the models'
//! batches do too); when at most `restore_share` of the last `restore_periods` overran, it goes back a
//! level. A shorter horizon sees less of the way ahead but keeps the loop on time: a late command is
//! worse than a shortsighted one.

use bvip_types::InvalidSetting;
use serde::{Deserialize, Serialize};

/// The `[mpc.degrade]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DegradeConfig {
    /// Degrade at all (off: the configured horizons always, as `bvip eval` runs them, whose walks must
    /// not depend on the machine's speed).
    pub enabled: bool,
    /// A period overran when its work took longer than this, s: the sample interval T (lower it to
    /// leave the machine room for other work).
    pub budget_s: f64,
    /// Go down a level when more than this share of the window's solved periods overran.
    pub overrun_share: f64,
    /// The window, solved periods.
    pub window_periods: u32,
    /// Go back up a level when at most this share of the last `restore_periods` overran.
    pub restore_share: f64,
    /// The restore window, solved periods.
    pub restore_periods: u32,
    /// The horizons of each level below the configured one, as a share of it, in decreasing order.
    pub horizon_scales: Vec<f64>,
}

impl Default for DegradeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            budget_s: bvip_msgs::defaults::PLANNING_STEP_S,
            // A few late periods in a second are the machine's noise; a fifth is a trend.
            overrun_share: 0.2,
            window_periods: 50,
            restore_share: 0.02,
            // 10 s: long enough that a level is not left on a brief quiet spell.
            restore_periods: 500,
            horizon_scales: vec![0.67, 0.5],
        }
    }
}

impl DegradeConfig {
    /// Refuses settings that cannot work, naming the key.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if !(self.budget_s.is_finite() && self.budget_s > 0.0) {
            return Err(InvalidSetting::new(
                "mpc.degrade.budget_s",
                self.budget_s,
                "must be positive",
            ));
        }
        for (key, v) in [
            ("mpc.degrade.overrun_share", self.overrun_share),
            ("mpc.degrade.restore_share", self.restore_share),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(InvalidSetting::new(key, v, "must be between 0 and 1"));
            }
        }
        if self.restore_share >= self.overrun_share {
            return Err(InvalidSetting::new(
                "mpc.degrade.restore_share",
                self.restore_share,
                format!(
                    "must be below mpc.degrade.overrun_share ({}), or the levels would flap",
                    self.overrun_share
                ),
            ));
        }
        for (key, v) in [
            ("mpc.degrade.window_periods", self.window_periods),
            ("mpc.degrade.restore_periods", self.restore_periods),
        ] {
            if v == 0 {
                return Err(InvalidSetting::new(key, v, "must be at least 1"));
            }
        }
        let mut last = 1.0;
        for &s in &self.horizon_scales {
            if !(s.is_finite() && s > 0.0 && s < last) {
                return Err(InvalidSetting::new(
                    "mpc.degrade.horizon_scales",
                    format!("{:?}", self.horizon_scales),
                    "must be shares in (0, 1), each smaller than the one before",
                ));
            }
            last = s;
        }
        Ok(())
    }
}

/// A period's work as its status reports it, s: the period's own time and, when it used a
/// linearisation made ahead, that preparation's. More than T, and the commands lag their samples.
pub fn period_work_s(status: &bvip_msgs::MpcStatus) -> f64 {
    status.period_time_s
        + if status.linearised_ahead {
            status.prepare_time_s
        } else {
            0.0
        }
}

/// The horizons one level plans over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Horizons {
    /// M_h, steps.
    pub human_steps: usize,
    /// M_r, steps.
    pub robot_steps: usize,
}

/// The degradation's state.
#[derive(Debug, Clone)]
pub struct Degrader {
    config: DegradeConfig,
    full: Horizons,
    /// Blocks of each plan: a level's horizons keep at least one step per block.
    blocks: (usize, usize),
    level: usize,
    /// Solved periods and overruns in the window, and in the restore window.
    window: (u32, u32),
    restore: (u32, u32),
    degradations: u64,
}

impl Degrader {
    /// At the full horizons `full`, planned over `blocks` (human, robot) blocks.
    pub fn new(config: DegradeConfig, full: Horizons, blocks: (usize, usize)) -> Self {
        Self {
            config,
            full,
            blocks,
            level: 0,
            window: (0, 0),
            restore: (0, 0),
            degradations: 0,
        }
    }

    /// The level now: 0 at the configured horizons.
    pub fn level(&self) -> usize {
        self.level
    }

    /// Times a level was given up for a shorter one.
    pub fn degradations(&self) -> u64 {
        self.degradations
    }

    /// The horizons of the level now.
    pub fn horizons(&self) -> Horizons {
        let Some(scale) = self
            .level
            .checked_sub(1)
            .map(|i| self.config.horizon_scales[i])
        else {
            return self.full;
        };
        let scaled = |steps: usize, blocks: usize, floor: usize| {
            ((steps as f64 * scale).round() as usize)
                .max(blocks + 1)
                .max(floor)
                .min(steps)
        };
        let robot_steps = scaled(self.full.robot_steps, self.blocks.1, 2);
        Horizons {
            human_steps: scaled(self.full.human_steps, self.blocks.0, robot_steps),
            robot_steps,
        }
    }

    /// A solved period's work, s: true when the level changed (the caller plans afresh: its previous
    /// plan has the old horizons).
    pub fn observe(&mut self, work_s: f64) -> bool {
        let c = &self.config;
        if !c.enabled {
            return false;
        }
        let over = u32::from(work_s > c.budget_s);
        self.window = (self.window.0 + 1, self.window.1 + over);
        self.restore = (self.restore.0 + 1, self.restore.1 + over);
        let share = |(n, k): (u32, u32)| f64::from(k) / f64::from(n.max(1));
        if self.window.0 >= c.window_periods {
            let overran = share(self.window) > c.overrun_share;
            self.window = (0, 0);
            if overran && self.level < c.horizon_scales.len() {
                self.level += 1;
                self.degradations += 1;
                self.restore = (0, 0);
                return true;
            }
        }
        if self.restore.0 >= c.restore_periods {
            let quiet = share(self.restore) <= c.restore_share;
            self.restore = (0, 0);
            if quiet && self.level > 0 {
                self.level -= 1;
                self.window = (0, 0);
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FULL: Horizons = Horizons {
        human_steps: 75,
        robot_steps: 25,
    };

    #[test]
    fn a_busy_machine_shortens_the_horizons_level_by_level_and_a_quiet_one_restores_them() {
        let mut d = Degrader::new(DegradeConfig::default(), FULL, (5, 5));
        assert_eq!(d.horizons(), FULL);
        // One period in ten late: the machine's noise, no change over 10 s.
        assert!(!(0..500).any(|k| d.observe(if k % 10 == 0 { 0.03 } else { 0.01 })));
        assert_eq!(d.level(), 0);
        // Every other period late: down a level after one window (50 periods), then the next.
        let changes: Vec<usize> = (0..200)
            .filter(|&k| d.observe(if k % 2 == 0 { 0.03 } else { 0.01 }))
            .collect();
        assert_eq!(changes, [49, 99], "no level below the last");
        assert_eq!(d.level(), 2);
        assert_eq!(
            d.horizons(),
            Horizons {
                human_steps: 38,
                robot_steps: 13
            }
        );
        assert_eq!(d.degradations(), 2);
        // Quiet again: a level back every 500 quiet periods (the first restore window still held the
        // busy spell's last 100 periods, half of them late).
        let changes: Vec<usize> = (0..2000).filter(|_| d.observe(0.01)).collect();
        assert_eq!(changes, [899, 1399]);
        assert_eq!(d.horizons(), FULL);
    }

    #[test]
    fn off_it_never_changes_and_the_horizons_keep_a_step_per_block() {
        let off = DegradeConfig {
            enabled: false,
            ..DegradeConfig::default()
        };
        let mut d = Degrader::new(off, FULL, (5, 5));
        assert!(!(0..1000).any(|_| d.observe(1.0)));
        let tight = DegradeConfig {
            horizon_scales: vec![0.1],
            ..DegradeConfig::default()
        };
        let mut d = Degrader::new(tight, FULL, (5, 5));
        while !d.observe(1.0) {}
        let h = d.horizons();
        assert_eq!((h.human_steps, h.robot_steps), (8, 6));
    }

    #[test]
    fn settings_that_cannot_work_are_refused_by_name() {
        let bad = |c: DegradeConfig| c.validate().unwrap_err().key;
        let d = DegradeConfig::default;
        assert_eq!(
            bad(DegradeConfig {
                horizon_scales: vec![0.5, 0.6],
                ..d()
            }),
            "mpc.degrade.horizon_scales"
        );
        assert_eq!(
            bad(DegradeConfig {
                restore_share: 0.3,
                ..d()
            }),
            "mpc.degrade.restore_share"
        );
        assert_eq!(
            bad(DegradeConfig {
                window_periods: 0,
                ..d()
            }),
            "mpc.degrade.window_periods"
        );
        assert_eq!(
            bad(DegradeConfig {
                overrun_share: f64::NAN,
                ..d()
            }),
            "mpc.degrade.overrun_share"
        );
        d().validate().unwrap();
    }
}
