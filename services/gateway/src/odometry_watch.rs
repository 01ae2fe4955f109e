//! Checks the robot's odometry against what the robot can do, so that a broken sensor or a stop that
//! does not happen is caught on the robot: a pose that moves further between two samples than the
//! robot's fastest motion allows is a jump (a sensor fault, not motion), and a stop is *monitored*, not
//! trusted — in the manner of IEC 61800-5-2's safe stop 1 and safe operating stop: while the gateway
//! brakes, the measured speed must stay under a ramp of the least deceleration the robot must show, and
//! once that ramp is at rest the robot may not creep away from where it stopped. Pure.

use bvip_types::InvalidSetting;
use serde::{Deserialize, Serialize};

use crate::driver::{Odometry, Twist};

/// Settings of the odometry watch (`[gateway.odometry_watch]`). Defaults with reasons.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryWatchSettings {
    /// False turns the watch off (a backend whose odometry is not to be trusted for it).
    pub enabled: bool,
    /// A sample is a jump when the pose moved this much further than the fastest the robot can go in
    /// the time since the previous one (the reject limits: `reject_factor` times the speed limits), m
    /// (0.25: far above the pose noise of a few centimetres, far below a relocalisation error).
    pub max_jump_m: f64,
    /// The same for the heading, rad (0.35: 20°).
    pub max_jump_rad: f64,
    /// The least deceleration a stop must show, m/s² (0.5: half the deadman's 1 m/s², so a robot that
    /// brakes at all passes, one that keeps walking does not).
    pub min_braking_decel_mps2: f64,
    /// Time a stop gets before its ramp starts, s (0.4: the locomotion controller's lag and a gait
    /// cycle).
    pub braking_delay_s: f64,
    /// Measured speed above the ramp that is tolerated, m/s (0.1: odometry noise and the trot's ripple).
    pub speed_tolerance_mps: f64,
    /// How far the robot may move once the ramp is at rest, m (0.15: a stumble, not a walk).
    pub standstill_window_m: f64,
    /// A braking violation must last this long to count, s (0.1: five samples at 50 Hz; one noisy
    /// sample is not a failure).
    pub violation_time_s: f64,
}

impl Default for OdometryWatchSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            max_jump_m: 0.25,
            max_jump_rad: 0.35,
            min_braking_decel_mps2: 0.5,
            braking_delay_s: 0.4,
            speed_tolerance_mps: 0.1,
            standstill_window_m: 0.15,
            violation_time_s: 0.1,
        }
    }
}

impl OdometryWatchSettings {
    /// Refuses settings the watch cannot apply, naming the key under `table`.
    pub fn validate(&self, table: &str) -> Result<(), InvalidSetting> {
        InvalidSetting::require_positive(
            table,
            &[
                ("max_jump_m", self.max_jump_m),
                ("max_jump_rad", self.max_jump_rad),
                ("min_braking_decel_mps2", self.min_braking_decel_mps2),
                ("braking_delay_s", self.braking_delay_s),
                ("speed_tolerance_mps", self.speed_tolerance_mps),
                ("standstill_window_m", self.standstill_window_m),
                ("violation_time_s", self.violation_time_s),
            ],
        )
    }
}

/// What the watch found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OdometryAlarm {
    /// The odometry reported a value that is not a number.
    NonFinite,
    /// The pose moved `moved_m` and turned `turned_rad` in `dt_s`, beyond what the robot can.
    Jump {
        /// Distance between the two samples, m.
        moved_m: f64,
        /// Heading change between them, rad.
        turned_rad: f64,
        /// Time between them, s.
        dt_s: f64,
    },
    /// Stopping, the robot went `speed_mps` where the ramp allowed `allowed_mps`, `stopping_s` into
    /// the stop.
    BrakingTooSlow {
        /// Measured speed, m/s.
        speed_mps: f64,
        /// What the monitored ramp allowed, m/s.
        allowed_mps: f64,
        /// Time since the stop began, s.
        stopping_s: f64,
    },
    /// At rest, the robot moved `moved_m` from where it came to rest.
    Creep {
        /// Distance from the rest pose, m.
        moved_m: f64,
    },
}

impl OdometryAlarm {
    /// A line for the status's faults and the log.
    pub fn describe(&self) -> String {
        match *self {
            Self::NonFinite => "odometry: a value that is not a number".into(),
            Self::Jump {
                moved_m,
                turned_rad,
                dt_s,
            } => format!(
                "odometry: jumped {moved_m:.2} m and {turned_rad:.2} rad in {:.0} ms",
                dt_s * 1e3
            ),
            Self::BrakingTooSlow {
                speed_mps,
                allowed_mps,
                stopping_s,
            } => format!(
                "braking: {speed_mps:.2} m/s measured {stopping_s:.2} s into a stop, the ramp allows \
                 {allowed_mps:.2} m/s"
            ),
            Self::Creep { moved_m } => {
                format!("standstill: moved {moved_m:.2} m after coming to rest")
            }
        }
    }
}

/// The current stop as the watch follows it.
#[derive(Debug, Clone, Copy)]
struct Stop {
    began_ns: u64,
    /// The speed the ramp starts from: the faster of the measured and the commanded speed when the
    /// stop began, m/s.
    from_mps: f64,
    /// Where the robot was when the ramp reached rest.
    rest_at: Option<(f64, f64)>,
    violating_since_ns: Option<u64>,
    /// The stop has already raised its alarm.
    alarmed: bool,
}

/// The odometry watch.
#[derive(Debug, Clone)]
pub struct OdometryWatch {
    settings: OdometryWatchSettings,
    max_speed_mps: f64,
    max_yaw_rate_radps: f64,
    last: Option<(Odometry, u64)>,
    stop: Option<Stop>,
}

impl OdometryWatch {
    /// A watch with `settings`, for a robot that can at most move `max_speed_mps` and turn
    /// `max_yaw_rate_radps` (the fastest commands the safety layer lets through before it rejects).
    pub fn new(
        settings: OdometryWatchSettings,
        max_speed_mps: f64,
        max_yaw_rate_radps: f64,
    ) -> Self {
        Self {
            settings,
            max_speed_mps,
            max_yaw_rate_radps,
            last: None,
            stop: None,
        }
    }

    /// Checks one odometry sample taken at `now_ns`. `stopping`: the gateway is braking the robot to
    /// rest this tick (a deadman, e-stop, fault, protective or shutdown stop), with `applied` the twist
    /// it passed to the drivers. Returns an alarm at most once per jump and once per stop.
    pub fn check(
        &mut self,
        odom: &Odometry,
        stopping: bool,
        applied: Twist,
        now_ns: u64,
    ) -> Option<OdometryAlarm> {
        if !self.settings.enabled {
            return None;
        }
        let p = odom.pose;
        let t = odom.twist;
        if ![p.x, p.y, p.yaw, t.vx, t.vy, t.wz]
            .iter()
            .all(|v| v.is_finite())
        {
            // Not kept as the previous sample: the next good one is judged against the last good one.
            return Some(OdometryAlarm::NonFinite);
        }
        let jump = self.last.and_then(|(prev, at_ns)| {
            let dt_s = now_ns.saturating_sub(at_ns) as f64 * 1e-9;
            let moved_m = (p.x - prev.pose.x).hypot(p.y - prev.pose.y);
            let turned_rad = bvip_types::wrap_angle(p.yaw - prev.pose.yaw).abs();
            (moved_m > self.max_speed_mps * dt_s + self.settings.max_jump_m
                || turned_rad > self.max_yaw_rate_radps * dt_s + self.settings.max_jump_rad)
                .then_some(OdometryAlarm::Jump {
                    moved_m,
                    turned_rad,
                    dt_s,
                })
        });
        self.last = Some((*odom, now_ns));
        if jump.is_some() {
            // A jumped pose says nothing about braking: the stop is judged afresh from here.
            if let Some(stop) = &mut self.stop {
                stop.rest_at = None;
            }
            return jump;
        }
        if !stopping {
            self.stop = None;
            return None;
        }
        self.braking(p.x, p.y, t.vx.hypot(t.vy), applied, now_ns)
    }

    fn braking(
        &mut self,
        x: f64,
        y: f64,
        speed_mps: f64,
        applied: Twist,
        now_ns: u64,
    ) -> Option<OdometryAlarm> {
        let s = &self.settings;
        let stop = self.stop.get_or_insert(Stop {
            began_ns: now_ns,
            from_mps: speed_mps.max(applied.vx.hypot(applied.vy)),
            rest_at: None,
            violating_since_ns: None,
            alarmed: false,
        });
        let stopping_s = now_ns.saturating_sub(stop.began_ns) as f64 * 1e-9;
        let ramp_mps = (stop.from_mps
            - s.min_braking_decel_mps2 * (stopping_s - s.braking_delay_s).max(0.0))
        .max(0.0);
        let allowed_mps = ramp_mps + s.speed_tolerance_mps;
        if ramp_mps == 0.0 && stop.rest_at.is_none() {
            stop.rest_at = Some((x, y));
        }
        let moved_m = stop.rest_at.map_or(0.0, |(rx, ry)| (x - rx).hypot(y - ry));
        let violation = if speed_mps > allowed_mps {
            Some(OdometryAlarm::BrakingTooSlow {
                speed_mps,
                allowed_mps,
                stopping_s,
            })
        } else if moved_m > s.standstill_window_m {
            Some(OdometryAlarm::Creep { moved_m })
        } else {
            None
        };
        let Some(alarm) = violation else {
            stop.violating_since_ns = None;
            return None;
        };
        let since = *stop.violating_since_ns.get_or_insert(now_ns);
        let lasted_s = now_ns.saturating_sub(since) as f64 * 1e-9;
        // A creep has no noise to ride out: the window already is the tolerance.
        let lasted = matches!(alarm, OdometryAlarm::Creep { .. }) || lasted_s >= s.violation_time_s;
        if lasted && !stop.alarmed {
            stop.alarmed = true;
            return Some(alarm);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_types::Pose;

    const MS: u64 = 1_000_000;

    fn odom(x: f64, yaw: f64, vx: f64) -> Odometry {
        Odometry {
            pose: Pose { x, y: 0.0, yaw },
            twist: Twist {
                vx,
                vy: 0.0,
                wz: 0.0,
            },
        }
    }

    fn watch() -> OdometryWatch {
        OdometryWatch::new(OdometryWatchSettings::default(), 3.0, 3.0)
    }

    #[test]
    fn motion_the_robot_can_make_passes_and_a_jump_does_not() {
        let mut w = watch();
        // 1.5 m/s sampled at 50 Hz, a turn at 1.5 rad/s: what the robot does.
        for k in 0..50u64 {
            let t = k as f64 * 0.02;
            let alarm = w.check(
                &odom(1.5 * t, 1.5 * t, 1.5),
                false,
                Twist::default(),
                k * 20 * MS,
            );
            assert_eq!(alarm, None, "sample {k}");
        }
        // 0.35 m further in one sample: a jump, whether or not the robot is stopping.
        let p = 1.5 * 0.98;
        let jump = w.check(
            &odom(p + 0.35, 1.47, 1.5),
            false,
            Twist::default(),
            1000 * MS,
        );
        assert!(
            matches!(jump, Some(OdometryAlarm::Jump { moved_m, .. }) if (moved_m - 0.35).abs() < 1e-9)
        );
        // Judged against the jumped sample from then on: a single alarm.
        assert_eq!(
            w.check(
                &odom(p + 0.38, 1.5, 1.5),
                false,
                Twist::default(),
                1020 * MS
            ),
            None
        );
        let turned = w.check(
            &odom(p + 0.41, 2.2, 1.5),
            false,
            Twist::default(),
            1040 * MS,
        );
        assert!(matches!(turned, Some(OdometryAlarm::Jump { turned_rad, .. }) if turned_rad > 0.6));
        // After a long gap (a sensor that was silent) the allowance grows with the time.
        assert_eq!(
            w.check(&odom(p + 1.5, 2.2, 1.5), false, Twist::default(), 1540 * MS),
            None
        );
        assert_eq!(
            w.check(
                &odom(f64::NAN, 2.2, 1.5),
                false,
                Twist::default(),
                1560 * MS
            ),
            Some(OdometryAlarm::NonFinite)
        );
    }

    /// Samples a stop from 1 m/s that brakes at `decel_mps2` after `lag_s`, then stands (or creeps at
    /// `creep_mps`); the first alarm and when.
    fn stop_at(decel_mps2: f64, lag_s: f64, creep_mps: f64) -> Option<(OdometryAlarm, f64)> {
        let mut w = watch();
        let mut x = 0.0;
        for k in 0..250u64 {
            let t = k as f64 * 0.02;
            let v = (1.0 - decel_mps2 * (t - lag_s).max(0.0)).max(creep_mps);
            x += v * 0.02;
            if let Some(a) = w.check(&odom(x, 0.0, v), true, Twist::default(), k * 20 * MS) {
                return Some((a, t));
            }
        }
        None
    }

    #[test]
    fn a_stop_that_brakes_passes_and_one_that_does_not_is_caught() {
        // The simulated quadruped's own stop (1 m/s², 0.15 s lag) and a sluggish one (0.6 m/s²,
        // 0.35 s) pass.
        assert_eq!(stop_at(1.0, 0.15, 0.0), None);
        assert_eq!(stop_at(0.6, 0.35, 0.0), None);
        // Not braking at all: caught once the ramp has fallen below 0.9 m/s, after 0.2 s + 0.1 s.
        let (alarm, t) = stop_at(0.0, 0.0, 0.0).expect("no alarm for a robot that keeps walking");
        assert!(
            matches!(alarm, OdometryAlarm::BrakingTooSlow { .. }),
            "{alarm:?}"
        );
        assert!((0.65..=0.75).contains(&t), "alarm at {t} s");
        // Braking too weakly (0.3 m/s²): caught before it would have stopped.
        let (_, t) = stop_at(0.3, 0.15, 0.0).expect("no alarm for a weak stop");
        assert!(t < 3.0, "alarm at {t} s");
        // Stopping but creeping on at 0.08 m/s, under the speed tolerance: the standstill window
        // catches it once 0.15 m is covered after the ramp's rest (2.4 s).
        let (alarm, t) = stop_at(1.0, 0.15, 0.08).expect("no alarm for a creeping robot");
        assert!(matches!(alarm, OdometryAlarm::Creep { .. }), "{alarm:?}");
        assert!((4.2..=4.4).contains(&t), "creep caught at {t} s");
    }

    #[test]
    fn the_ramp_starts_from_the_commanded_speed_when_it_leads() {
        // The robot measured at 0.5 m/s but commanded 1.0 (still accelerating under its lag): a
        // speed of 0.9 m/s in the stop's first moments is not a failure.
        let mut w = watch();
        let applied = Twist {
            vx: 1.0,
            vy: 0.0,
            wz: 0.0,
        };
        assert_eq!(w.check(&odom(0.0, 0.0, 0.5), true, applied, 0), None);
        for k in 1..10u64 {
            let x = 0.9 * 0.02 * k as f64;
            assert_eq!(
                w.check(&odom(x, 0.0, 0.9), true, Twist::default(), k * 20 * MS),
                None
            );
        }
        // Leaving the stop forgets it.
        assert_eq!(
            w.check(&odom(0.2, 0.0, 0.9), false, applied, 200 * MS),
            None
        );
        assert!(w.stop.is_none());
    }

    #[test]
    fn settings_that_cannot_be_applied_are_refused_by_name() {
        let mut s = OdometryWatchSettings::default();
        assert_eq!(s.validate("gateway.odometry_watch"), Ok(()));
        s.min_braking_decel_mps2 = 0.0;
        let e = s.validate("gateway.odometry_watch").unwrap_err();
        assert_eq!(e.key, "gateway.odometry_watch.min_braking_decel_mps2");
    }
}
