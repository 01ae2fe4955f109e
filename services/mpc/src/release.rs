//! The release guard: a person who does not move under a strong pull is not pulled on.
//!
//! The human motion planner pulls harder the farther the person lags their waypoints. A person who
//! cannot follow — held against a wall, stopped by something the map does not show, or simply
//! standing their ground — would be pulled at up to F_max for as long as that lasts, with the robot
//! straining or circling them. So when the measured tension stays at or above `tension_n` while the
//! person moves slower than `speed_mps` for `after_s`, the pull is released for `for_s`: the robot
//! stands and the leash is held at F_min; then planning starts afresh.

use serde::{Deserialize, Serialize};

/// The `[mpc.release]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReleaseConfig {
    /// A pull at or above this counts as strong, N.
    pub tension_n: f64,
    /// A person slower than this is not moving, m/s.
    pub speed_mps: f64,
    /// A strong pull that moves nobody for this long is released, s.
    pub after_s: f64,
    /// How long the pull stays released, s.
    pub for_s: f64,
}

impl Default for ReleaseConfig {
    fn default() -> Self {
        Self {
            tension_n: bvip_msgs::defaults::STRONG_PULL_N,
            speed_mps: bvip_msgs::defaults::STILL_SPEED_MPS,
            // Setting off from rest takes a person about a second under a strong pull.
            after_s: 3.0,
            for_s: 2.0,
        }
    }
}

/// The guard's state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PullRelease {
    /// Since when the pull has been strong and the person still, s.
    since_s: Option<f64>,
    /// The pull is released until then, s.
    until_s: Option<f64>,
    releases: u64,
}

impl PullRelease {
    /// Whether the pull is released at `now_s`, given the measured tension (N) and the person's speed
    /// (m/s) — `None` when either is stale, which neither starts nor ends a release.
    pub fn update(
        &mut self,
        config: &ReleaseConfig,
        now_s: f64,
        measured: Option<(f64, f64)>,
    ) -> bool {
        if let Some(until) = self.until_s {
            if now_s < until {
                return true;
            }
            self.until_s = None;
        }
        match measured {
            Some((tension_n, speed_mps))
                if tension_n >= config.tension_n && speed_mps < config.speed_mps =>
            {
                let since = *self.since_s.get_or_insert(now_s);
                if now_s - since >= config.after_s {
                    self.since_s = None;
                    self.until_s = Some(now_s + config.for_s);
                    self.releases += 1;
                    return true;
                }
                false
            }
            _ => {
                self.since_s = None;
                false
            }
        }
    }

    /// Releases so far.
    pub fn releases(&self) -> u64 {
        self.releases
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strong_pull_that_moves_nobody_is_released_for_a_while() {
        let c = ReleaseConfig::default();
        let mut g = PullRelease::default();
        // Setting off: 2 s of strong pull at rest, then walking: never released.
        for k in 0..100 {
            assert!(!g.update(&c, k as f64 * 0.02, Some((18.0, 0.0))));
        }
        assert!(!g.update(&c, 2.0, Some((18.0, 0.5))));
        // Standing under 15 N: released after 3 s, for 2 s, whatever is measured meanwhile.
        let start = 10.0;
        let released_at = (0..400)
            .map(|k| start + k as f64 * 0.02)
            .find(|&t| g.update(&c, t, Some((15.0, 0.02))))
            .expect("released");
        assert!((released_at - (start + 3.0)).abs() < 0.03, "{released_at}");
        assert!(g.update(&c, released_at + 1.9, None));
        assert!(g.update(&c, released_at + 1.95, Some((1.0, 0.0))));
        assert!(!g.update(&c, released_at + 2.0, Some((15.0, 0.0))));
        assert_eq!(g.releases(), 1);
        // A gentle pull on a standing person, or a stale input, never counts.
        let mut g = PullRelease::default();
        for k in 0..500 {
            let measured = (k % 50 != 0).then_some((5.0, 0.0));
            assert!(!g.update(&c, k as f64 * 0.02, measured));
        }
        assert_eq!(g.releases(), 0);
        let bad = crate::Config {
            release: ReleaseConfig { for_s: 0.0, ..c },
            ..crate::Config::default()
        };
        let e = bad.validate().unwrap_err();
        assert_eq!(e.key, "mpc.release.for_s", "{e}");
    }
}
