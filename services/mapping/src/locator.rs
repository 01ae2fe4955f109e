//! From the gateway's raw sensor messages to the robot's and the person's states: the message-level
//! logic of the mapping service (stamps, validation, conversion), still without Zenoh.
//!
//! The robot's pose is taken from the odometry/SLAM input as the map pose (the gateway's pose source is
//! the SLAM pose in the map frame; scan matching comes later) and checked against the robot's inflated
//! layer. The person is filtered at the leash's rate; tag detections are folded in as they come.

use std::sync::Arc;

use bvip_msgs::{self as msgs, HeaderStamper, HumanSource};

use crate::person::{self, PersonFilter};
use crate::{Config, MapLayers};

/// Frame of the states this service publishes.
pub const MAP_FRAME: &str = "map";
/// Samples older than this behind the newest are dropped rather than filtered, s.
pub const MAX_REORDER_S: f64 = 0.1;
/// The largest coordinate of a pose or a tag taken, m: far past any building, and small enough that
/// the person's filter squares it without overflow.
pub const MAX_COORDINATE_M: f64 = 1e6;
/// The fastest speed and yaw rate taken from a sensor, m/s and rad/s: far past any walker or legged
/// robot, so only a broken or forged reading is refused.
pub const MAX_RATE: f64 = 100.0;
/// The longest leash reading taken (either way from zero), m.
pub const MAX_LEASH_M: f64 = 20.0;

/// Why an input was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// A field is NaN or infinite.
    #[error("{message}: field {field} is not finite")]
    NonFinite {
        /// The message type.
        message: &'static str,
        /// The field.
        field: &'static str,
    },
    /// A required field is missing.
    #[error("{message}: field {field} is missing")]
    Missing {
        /// The message type.
        message: &'static str,
        /// The field.
        field: &'static str,
    },
    /// Older than what was already filtered.
    #[error("{message}: stamp {stamp_ns} ns is more than {MAX_REORDER_S} s behind the newest")]
    Stale {
        /// The message type.
        message: &'static str,
        /// Its stamp.
        stamp_ns: u64,
    },
    /// No robot pose yet to place the person from.
    #[error("{message}: no robot pose yet")]
    NoRobotPose {
        /// The message type.
        message: &'static str,
    },
    /// A finite field outside what any real sensor reports.
    #[error("{message}: field {field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The message type.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The least value taken.
        min: f64,
        /// The greatest value taken.
        max: f64,
    },
    /// The person's filter left the finite numbers (a defect, or readings that agree with no
    /// motion): it starts afresh from the next fix instead of publishing them.
    #[error("{message}: the person's filter diverged and was reset")]
    Diverged {
        /// The message type.
        message: &'static str,
    },
    /// Nothing has placed the person yet (the leash slack, no torso tag): no state to publish.
    #[error("{message}: the person is not located yet (slack leash and no torso tag so far)")]
    NotLocated {
        /// The message type.
        message: &'static str,
    },
}

fn finite(message: &'static str, fields: &[(&'static str, f64)]) -> Result<(), Rejected> {
    match fields.iter().find(|(_, v)| !v.is_finite()) {
        Some((field, _)) => Err(Rejected::NonFinite { message, field }),
        None => Ok(()),
    }
}

/// Refuses the first of `fields` outside `[min, max]` (after [`finite`]).
fn within(
    message: &'static str,
    (min, max): (f64, f64),
    fields: &[(&'static str, f64)],
) -> Result<(), Rejected> {
    match fields.iter().find(|(_, v)| !(min..=max).contains(v)) {
        Some(&(field, value)) => Err(Rejected::OutOfRange {
            message,
            field,
            value,
            min,
            max,
        }),
        None => Ok(()),
    }
}

/// The robot's and the person's state, updated message by message.
pub struct Locator {
    config: Config,
    layers: Option<Arc<MapLayers>>,
    robot: Option<(person::Pose, person::Twist)>,
    filter: PersonFilter,
    filter_stamp_ns: Option<u64>,
    robot_stamper: HeaderStamper,
    human_stamper: HeaderStamper,
}

impl Locator {
    /// A locator for `robot_id` on `layers` (None: no map, the free-cell check always passes).
    pub fn new(config: Config, layers: Option<Arc<MapLayers>>, robot_id: &str) -> Self {
        Self {
            filter: PersonFilter::new(config.person_accel_psd),
            config,
            layers,
            robot: None,
            filter_stamp_ns: None,
            robot_stamper: HeaderStamper::new(robot_id, MAP_FRAME),
            human_stamper: HeaderStamper::new(robot_id, MAP_FRAME),
        }
    }

    /// The localized robot state for an odometry/SLAM message.
    pub fn on_odometry(&mut self, odom: &msgs::RobotState) -> Result<msgs::RobotState, Rejected> {
        const M: &str = "RobotState";
        let header = odom.header.as_ref().ok_or(Rejected::Missing {
            message: M,
            field: "header",
        })?;
        let pose = odom.pose.ok_or(Rejected::Missing {
            message: M,
            field: "pose",
        })?;
        let twist = odom.twist.unwrap_or_default();
        finite(
            M,
            &[
                ("pose.x", pose.x),
                ("pose.y", pose.y),
                ("pose.yaw", pose.yaw),
                ("twist.vx", twist.vx),
                ("twist.vy", twist.vy),
                ("twist.wz", twist.wz),
            ],
        )?;
        let far = (-MAX_COORDINATE_M, MAX_COORDINATE_M);
        within(M, far, &[("pose.x", pose.x), ("pose.y", pose.y)])?;
        within(
            M,
            (-MAX_RATE, MAX_RATE),
            &[
                ("twist.vx", twist.vx),
                ("twist.vy", twist.vy),
                ("twist.wz", twist.wz),
            ],
        )?;
        self.robot = Some((
            person::Pose {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
            },
            person::Twist {
                vx: twist.vx,
                vy: twist.vy,
                wz: twist.wz,
            },
        ));
        let on_free_cell = self
            .layers
            .as_ref()
            .is_none_or(|l| l.robot_on_free_cell(pose.x, pose.y));
        let mut out_header = self.robot_stamper.stamp_at(header.stamp_ns);
        out_header.source_stamp_ns = msgs::source_stamp_ns(header);
        Ok(msgs::RobotState {
            header: Some(out_header),
            pose: Some(pose),
            twist: Some(twist),
            pose_covariance: odom.pose_covariance.clone(),
            on_free_cell,
        })
    }

    /// Advances the person's filter to `stamp_ns`; false when the stamp is too old to use.
    fn advance_to(&mut self, stamp_ns: u64) -> bool {
        match self.filter_stamp_ns {
            Some(last) if stamp_ns.saturating_add((MAX_REORDER_S * 1e9) as u64) <= last => false,
            Some(last) if stamp_ns > last => {
                self.filter.predict((stamp_ns - last) as f64 * 1e-9);
                self.filter_stamp_ns = Some(stamp_ns);
                true
            }
            Some(_) => true,
            None => {
                self.filter_stamp_ns = Some(stamp_ns);
                true
            }
        }
    }

    /// The latest robot pose, with the person's filter advanced to `stamp_ns`: what a person
    /// measurement of type `message` needs before it is folded in.
    fn robot_at(
        &mut self,
        message: &'static str,
        stamp_ns: u64,
    ) -> Result<(person::Pose, person::Twist), Rejected> {
        let robot = self.robot.ok_or(Rejected::NoRobotPose { message })?;
        if !self.advance_to(stamp_ns) {
            return Err(Rejected::Stale { message, stamp_ns });
        }
        Ok(robot)
    }

    /// The person's state after a leash reading (published at the leash's rate).
    pub fn on_leash(&mut self, leash: &msgs::LeashState) -> Result<msgs::HumanState, Rejected> {
        const M: &str = "LeashState";
        let header = leash.header.as_ref().ok_or(Rejected::Missing {
            message: M,
            field: "header",
        })?;
        finite(
            M,
            &[
                ("tension_n", leash.tension_n),
                ("length_m", leash.length_m),
                ("yaw_rad", leash.yaw_rad),
                ("pitch_rad", leash.pitch_rad),
                ("length_rate_mps", leash.length_rate_mps),
                ("direction_yaw_rate_radps", leash.direction_yaw_rate_radps),
            ],
        )?;
        // A noisy encoder near zero may read just below it: that is no fix (the person predicted),
        // not a broken reading.
        within(
            M,
            (-MAX_LEASH_M, MAX_LEASH_M),
            &[("length_m", leash.length_m)],
        )?;
        within(
            M,
            (-MAX_RATE, MAX_RATE),
            &[
                ("length_rate_mps", leash.length_rate_mps),
                ("direction_yaw_rate_radps", leash.direction_yaw_rate_radps),
            ],
        )?;
        let (robot, twist) = self.robot_at(M, header.stamp_ns)?;
        let reading = person::LeashReading::from(leash);
        let fixed = person::fold_leash(
            &mut self.filter,
            &robot,
            &twist,
            &self.config.leash_mount(),
            &reading,
            &self.config.noise,
        );
        self.check_filter(M)?;
        if !self.filter.is_initialised() {
            return Err(Rejected::NotLocated { message: M });
        }
        let source = if fixed {
            HumanSource::Leash
        } else {
            HumanSource::Predicted
        };
        let mut out_header = self.human_stamper.stamp_at(header.stamp_ns);
        out_header.source_stamp_ns = msgs::source_stamp_ns(header);
        Ok(self.human_state(out_header, source))
    }

    /// Folds in a torso tag detection.
    pub fn on_torso(&mut self, torso: &msgs::TorsoDetection) -> Result<(), Rejected> {
        const M: &str = "TorsoDetection";
        let header = torso.header.as_ref().ok_or(Rejected::Missing {
            message: M,
            field: "header",
        })?;
        let p = torso.position.ok_or(Rejected::Missing {
            message: M,
            field: "position",
        })?;
        finite(
            M,
            &[
                ("position.x", p.x),
                ("position.y", p.y),
                ("sigma_m", torso.sigma_m),
            ],
        )?;
        let far = (-MAX_COORDINATE_M, MAX_COORDINATE_M);
        within(M, far, &[("position.x", p.x), ("position.y", p.y)])?;
        // 0 (or less) asks for the configured noise; a given one must be a real camera's.
        if torso.sigma_m > 0.0 {
            within(M, (1e-4, 1e3), &[("sigma_m", torso.sigma_m)])?;
        }
        let (robot, _) = self.robot_at(M, header.stamp_ns)?;
        let mut noise = self.config.noise;
        if torso.sigma_m > 0.0 {
            noise.tag_sigma_m = torso.sigma_m;
        }
        if let Some(fix) = person::fix_from_tag(&robot, (p.x, p.y), &noise) {
            self.filter.update(&fix);
        }
        self.check_filter(M)
    }

    /// Resets the person's filter when it left the finite numbers, so that it never publishes them.
    fn check_filter(&mut self, message: &'static str) -> Result<(), Rejected> {
        let p = self.filter.position();
        let v = self.filter.velocity();
        let finite = [p.x, p.y, v.x, v.y].iter().all(|x| x.is_finite())
            && self
                .filter
                .position_covariance()
                .iter()
                .all(|x| x.is_finite())
            && self
                .filter
                .velocity_covariance()
                .iter()
                .all(|x| x.is_finite());
        if finite {
            return Ok(());
        }
        self.filter = PersonFilter::new(self.config.person_accel_psd);
        self.filter_stamp_ns = None;
        Err(Rejected::Diverged { message })
    }

    fn human_state(&self, header: msgs::Header, source: HumanSource) -> msgs::HumanState {
        let p = self.filter.position();
        let v = self.filter.velocity();
        let pc = self.filter.position_covariance();
        let vc = self.filter.velocity_covariance();
        msgs::HumanState {
            header: Some(header),
            position: Some(msgs::Vec2 { x: p.x, y: p.y }),
            velocity: Some(msgs::Vec2 { x: v.x, y: v.y }),
            position_covariance: Some(msgs::Covariance2 {
                values: pc.transpose().iter().copied().collect(),
            }),
            velocity_covariance: Some(msgs::Covariance2 {
                values: vc.transpose().iter().copied().collect(),
            }),
            source: source as i32,
            quality: self.filter.quality(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(stamp_ns: u64) -> Option<msgs::Header> {
        Some(msgs::Header {
            stamp_ns,
            ..Default::default()
        })
    }

    fn odom(stamp_ns: u64, x: f64) -> msgs::RobotState {
        msgs::RobotState {
            header: header(stamp_ns),
            pose: Some(msgs::Pose2D {
                x,
                y: 0.0,
                yaw: 0.0,
            }),
            twist: Some(msgs::Twist2D {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            }),
            ..Default::default()
        }
    }

    fn leash(stamp_ns: u64, slack: bool) -> msgs::LeashState {
        msgs::LeashState {
            header: header(stamp_ns),
            tension_n: 5.0,
            length_m: 1.5,
            yaw_rad: std::f64::consts::PI,
            slack,
            ..Default::default()
        }
    }

    #[test]
    fn locates_the_person_behind_the_robot_and_tracks_its_speed() {
        let mut loc = Locator::new(Config::default(), None, "guide1");
        assert!(matches!(
            loc.on_leash(&leash(1, false)),
            Err(Rejected::NoRobotPose { .. })
        ));
        // A slack leash before any fix places nobody: no state at the map's origin.
        loc.on_odometry(&odom(0, 0.0)).unwrap();
        assert_eq!(
            loc.on_leash(&leash(0, true)).unwrap_err(),
            Rejected::NotLocated {
                message: "LeashState"
            }
        );
        let mut last = None;
        for k in 0..200u64 {
            let t = k * 20_000_000;
            let x = 0.5 * k as f64 * 0.02;
            let r = loc.on_odometry(&odom(t, x)).unwrap();
            assert_eq!(r.header.as_ref().unwrap().source_stamp_ns, t);
            last = Some(loc.on_leash(&leash(t, false)).unwrap());
        }
        let h = last.unwrap();
        let p = h.position.unwrap();
        let v = h.velocity.unwrap();
        assert!(
            (p.x - (0.5 * 199.0 * 0.02 - 0.25 - 1.5)).abs() < 0.01,
            "{p:?}"
        );
        assert!((v.x - 0.5).abs() < 0.05, "{v:?}");
        assert_eq!(h.source, HumanSource::Leash as i32);
        assert_eq!(h.position_covariance.unwrap().values.len(), 4);
        // Slack: predicted only.
        let h = loc.on_leash(&leash(200 * 20_000_000, true)).unwrap();
        assert_eq!(h.source, HumanSource::Predicted as i32);
    }

    #[test]
    fn bad_and_stale_inputs_are_rejected_by_name() {
        let mut loc = Locator::new(Config::default(), None, "guide1");
        let mut bad = odom(1, 0.0);
        bad.pose.as_mut().unwrap().yaw = f64::NAN;
        assert_eq!(
            loc.on_odometry(&bad).unwrap_err(),
            Rejected::NonFinite {
                message: "RobotState",
                field: "pose.yaw"
            }
        );
        assert!(matches!(
            loc.on_odometry(&msgs::RobotState::default()),
            Err(Rejected::Missing {
                field: "header",
                ..
            })
        ));
        loc.on_odometry(&odom(1_000_000_000, 0.0)).unwrap();
        loc.on_leash(&leash(1_000_000_000, false)).unwrap();
        let mut inf = leash(1_020_000_000, false);
        inf.length_m = f64::INFINITY;
        assert!(
            loc.on_leash(&inf)
                .unwrap_err()
                .to_string()
                .contains("length_m")
        );
        assert!(matches!(
            loc.on_leash(&leash(800_000_000, false)),
            Err(Rejected::Stale { .. })
        ));
    }

    /// Finite but impossible readings (found by the fuzzer: a pose of 1e308 m, a leash rate of
    /// NaN) are refused by name, and the person's state stays finite whatever comes.
    #[test]
    fn impossible_readings_are_refused_and_the_state_stays_finite() {
        let mut loc = Locator::new(Config::default(), None, "guide1");
        let far = odom(1, f64::MAX);
        let err = loc.on_odometry(&far).unwrap_err();
        assert!(
            matches!(
                err,
                Rejected::OutOfRange {
                    field: "pose.x",
                    ..
                }
            ),
            "{err}"
        );
        let mut fast = odom(1, 0.0);
        fast.twist.as_mut().unwrap().wz = 1e18;
        assert!(
            loc.on_odometry(&fast)
                .unwrap_err()
                .to_string()
                .contains("twist.wz")
        );
        loc.on_odometry(&odom(1_000_000_000, 0.0)).unwrap();
        let mut long = leash(1_000_000_000, false);
        long.length_m = 1e18;
        assert!(matches!(
            loc.on_leash(&long).unwrap_err(),
            Rejected::OutOfRange {
                field: "length_m",
                ..
            }
        ));
        let mut rate = leash(1_000_000_000, false);
        rate.length_rate_mps = f64::NAN;
        assert!(matches!(
            loc.on_leash(&rate).unwrap_err(),
            Rejected::NonFinite {
                field: "length_rate_mps",
                ..
            }
        ));
        let tag = |sigma_m: f64, x: f64| msgs::TorsoDetection {
            header: header(1_000_000_000),
            position: Some(msgs::Vec2 { x, y: 0.0 }),
            sigma_m,
        };
        assert!(loc.on_torso(&tag(5e-324, -1.5)).is_err());
        assert!(loc.on_torso(&tag(0.1, 1e300)).is_err());
        // A stamp at the end of the clock neither wraps the reorder window nor poisons the state.
        let mut last = leash(u64::MAX, false);
        last.header.as_mut().unwrap().stamp_ns = u64::MAX;
        let _ = loc.on_leash(&last);
        for k in 0..50u64 {
            let t = 1_000_000_000 + k * 20_000_000;
            let _ = loc.on_odometry(&odom(t, 0.01 * k as f64));
            if let Ok(h) = loc.on_leash(&leash(t, false)) {
                let p = h.position.unwrap();
                assert!(p.x.is_finite() && p.y.is_finite(), "{h:?}");
            }
        }
    }
}
