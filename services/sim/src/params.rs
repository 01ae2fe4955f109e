//! Every model parameter, with its default and the reason or source for it. All are checked by
//! [`SimParams::validate`], which names the first bad field.

use serde::{Deserialize, Serialize};

use crate::SimError;

/// The quadruped robot and its locomotion controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotParams {
    /// Footprint radius, m. 0.30: a Unitree Go1/A1-class body is about 0.6 m long.
    pub radius_m: f64,
    /// Lag of the locomotion controller tracking the commanded twist, s. 0.15: gait-level controllers
    /// settle in a few steps at ~2 Hz gait.
    pub tracking_lag_s: f64,
    /// Forward/backward acceleration limit, m/s². 1.0: a comfortable guide-dog pace change.
    pub accel_x_mps2: f64,
    /// Lateral acceleration limit, m/s². 0.6: quadrupeds side-step less readily than they walk.
    pub accel_y_mps2: f64,
    /// Yaw acceleration limit, rad/s². 2.0.
    pub accel_wz_radps2: f64,
    /// Top body speeds the controller accepts (vx, vy, wz), m/s and rad/s. 1.5, 0.5, 1.5: Go1-class limits.
    pub max_vx_mps: f64,
    /// Lateral speed limit, m/s.
    pub max_vy_mps: f64,
    /// Yaw rate limit, rad/s.
    pub max_wz_radps: f64,
    /// Time constant of the tension history that slows the robot, s. 0.6: the controller integrates
    /// recent pulls over a few gait cycles (the paper's reason for learning the RDM).
    pub tension_memory_s: f64,
    /// Speed lost per N^exponent of filtered longitudinal pull, m/s. 0.012: 20 N costs ≈ 0.16 m/s.
    pub longitudinal_loss: f64,
    /// Speed lost per N^exponent of filtered lateral pull, m/s. 0.02: legs resist sideways pulls less.
    pub lateral_loss: f64,
    /// Yaw rate induced per N of filtered lateral pull, rad/s. 0.01: a sideways tug turns the body.
    pub yaw_per_lateral_n: f64,
    /// Exponent of the nonlinear tension-to-speed-loss law. 1.4: superlinear, small pulls barely matter.
    pub loss_exponent: f64,
    /// Gait ripple amplitude on forward speed, m/s. 0.03: trot oscillation seen in quadruped odometry.
    pub gait_ripple_mps: f64,
    /// Gait frequency, Hz. 2.0: trotting quadrupeds of this size.
    pub gait_hz: f64,
    /// Process noise on each velocity component, standard deviation per √s, m/s/√s. 0.02.
    pub process_noise: f64,
    /// A robot standing (a zero command held for [`STANCE_SETTLE_S`](crate::robot::STANCE_SETTLE_S)
    /// with its controller at rest) holds its place against a pull below this, N: the pull's speed
    /// losses above are a walking gait's, and a standing quadruped's stance resists a leash's hold
    /// tension. 30: well under the friction of a 12 kg robot's feet (μ ≈ 0.6 gives ≈ 70 N), well above
    /// the tension loop's hold. Chosen, not measured.
    pub stand_hold_n: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            radius_m: 0.30,
            tracking_lag_s: 0.15,
            accel_x_mps2: 1.0,
            accel_y_mps2: 0.6,
            accel_wz_radps2: 2.0,
            max_vx_mps: 1.5,
            max_vy_mps: 0.5,
            max_wz_radps: 1.5,
            tension_memory_s: 0.6,
            longitudinal_loss: 0.012,
            lateral_loss: 0.02,
            yaw_per_lateral_n: 0.01,
            loss_exponent: 1.4,
            gait_ripple_mps: 0.03,
            gait_hz: 2.0,
            process_noise: 0.02,
            stand_hold_n: 30.0,
        }
    }
}

/// The motorized leash on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeashParams {
    /// Attachment point behind the robot's centre, in the body frame, m (x, y). (-0.25, 0): the rear.
    pub attach_x_m: f64,
    /// Lateral attachment offset, m.
    pub attach_y_m: f64,
    /// Height of the attachment point, m. 0.45: top of a Go1-class body.
    pub attach_height_m: f64,
    /// Height of the person's hand, m. 0.90: a hand held at the hip.
    pub hand_height_m: f64,
    /// Shortest reeled length, m. 0.5: the hand must not touch the robot.
    pub min_length_m: f64,
    /// Longest reeled length, m. 2.0: the paper's leash scale.
    pub max_length_m: f64,
    /// Tension loop bandwidth of the motor, Hz. 8: a small geared BLDC with force feedback.
    pub bandwidth_hz: f64,
    /// Motor current limit, A. 5.0.
    pub current_limit_a: f64,
    /// Tension per ampere (torque constant / spool radius), N/A. 5.0: so the limit is 25 N, above the
    /// paper's 2-20 N range.
    pub newtons_per_amp: f64,
    /// Speed at which the motor reels in slack, m/s. 0.8.
    pub reel_speed_mps: f64,
    /// Stiffness at the length end stop, N/m (the clutch slips at the current limit). 400.
    pub end_stop_stiffness_npm: f64,
    /// Mechanical bandwidth of the motor and spool when driven by current, Hz. 30: a small BLDC with a
    /// light spool.
    pub motor_bandwidth_hz: f64,
    /// Friction of the gear and spool, N at the line. 1.0: why an outer loop needs integral action.
    pub friction_n: f64,
}

impl Default for LeashParams {
    fn default() -> Self {
        Self {
            attach_x_m: -0.25,
            attach_y_m: 0.0,
            attach_height_m: 0.45,
            hand_height_m: 0.90,
            min_length_m: 0.5,
            max_length_m: 2.0,
            bandwidth_hz: 8.0,
            current_limit_a: 5.0,
            newtons_per_amp: 5.0,
            reel_speed_mps: 0.8,
            end_stop_stiffness_npm: 400.0,
            motor_bandwidth_hz: 30.0,
            friction_n: 1.0,
        }
    }
}

impl LeashParams {
    /// The most the motor can pull, N.
    pub fn max_tension_n(&self) -> f64 {
        self.current_limit_a * self.newtons_per_amp
    }
}

/// One blindfolded person: how they answer the leash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PersonParams {
    /// Identifier, e.g. `v03`.
    pub id: String,
    /// Comfortable walking speed when fresh, m/s. Population 0.4-1.4 (Bohannon & Andrews 2011 give
    /// 0.94-1.43 m/s for sighted adults; blindfolded people walk slower).
    pub comfortable_speed_mps: f64,
    /// Tension below which the person does not move, N (personal threshold, 1-3 N).
    pub threshold_n: f64,
    /// Pull over the threshold at which the person has picked up their comfortable pace, N (0.5-2 N):
    /// how light a pull sets them walking.
    pub pickup_n: f64,
    /// Tension up to which the person keeps their comfortable pace, N (4-10 N); a harder pull hurries
    /// them.
    pub comfortable_tension_n: f64,
    /// Ratio of the fastest speed any pull gets out of them to their comfortable speed (1.2-1.5).
    pub max_speed_ratio: f64,
    /// Reaction delay to tension changes, s (0.1-0.5 s: human haptic reaction times).
    pub reaction_delay_s: f64,
    /// Time constant with which the felt tension follows the delayed tension, s (0.2-0.8): the response
    /// depends on the recent past, not just the present pull.
    pub tension_memory_s: f64,
    /// Time constant of speed changes, s (0.3-0.8).
    pub speed_lag_s: f64,
    /// Acceleration limit, m/s² (0.5-1.2).
    pub accel_mps2: f64,
    /// Deceleration limit, m/s² (0.8-1.5).
    pub decel_mps2: f64,
    /// Time constant of turning towards the pull direction, s (0.3-1.0).
    pub turn_time_s: f64,
    /// Fraction of comfortable speed lost to fatigue after a long walk (0.02-0.10).
    pub fatigue_fraction: f64,
    /// Time constant of fatigue, s (600-1800: minutes).
    pub fatigue_time_s: f64,
    /// Step cadence, Hz (1.6-2.0: 100-120 steps per minute).
    pub cadence_hz: f64,
    /// Relative speed ripple of the gait (0.04-0.10).
    pub step_ripple: f64,
    /// Lateral sway amplitude, m/s (0.02-0.06), at half the cadence.
    pub sway_mps: f64,
    /// Acceleration noise, m/s²/√s (0.05-0.15).
    pub noise: f64,
    /// Body radius for collisions, m. 0.25.
    pub radius_m: f64,
}

impl Default for PersonParams {
    fn default() -> Self {
        Self {
            id: "default".into(),
            comfortable_speed_mps: 0.9,
            threshold_n: 2.0,
            pickup_n: 1.0,
            comfortable_tension_n: 7.0,
            max_speed_ratio: 1.3,
            reaction_delay_s: 0.25,
            tension_memory_s: 0.4,
            speed_lag_s: 0.5,
            accel_mps2: 0.8,
            decel_mps2: 1.2,
            turn_time_s: 0.5,
            fatigue_fraction: 0.05,
            fatigue_time_s: 1200.0,
            cadence_hz: 1.8,
            step_ripple: 0.06,
            sway_mps: 0.03,
            noise: 0.08,
            radius_m: 0.25,
        }
    }
}

/// Sensor rates and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// Robot position noise (SLAM), m. 0.01.
    pub pose_sigma_m: f64,
    /// Robot yaw noise, rad. 0.005.
    pub yaw_sigma_rad: f64,
    /// Odometry velocity noise, m/s. 0.02.
    pub velocity_sigma_mps: f64,
    /// Force sensor noise, N. 0.1 (a load cell with an amplifier).
    pub force_sigma_n: f64,
    /// Length encoder noise, m. 0.002.
    pub length_sigma_m: f64,
    /// Leash direction IMU noise, rad (yaw and pitch). 0.02.
    pub direction_sigma_rad: f64,
    /// Motor encoder length-rate noise, m/s. 0.01 (a spool encoder's speed estimate).
    pub length_rate_sigma_mps: f64,
    /// Leash IMU gyro noise, rad/s. 0.01 (a MEMS gyro at 50 Hz, filtered).
    pub gyro_sigma_radps: f64,
    /// Torso tag detection: enabled.
    pub tag_enabled: bool,
    /// Tag position noise, m. 0.03 (AprilTag at 1-2 m with a wide-angle camera).
    pub tag_sigma_m: f64,
    /// Probability a tag is detected in a frame. 0.9.
    pub tag_detection_prob: f64,
    /// LiDAR scan rate, Hz. 10 (common 2D LiDARs).
    pub lidar_hz: f64,
    /// LiDAR beams per scan. 360.
    pub lidar_beams: usize,
    /// LiDAR range limits, m. 0.1 - 12.
    pub lidar_min_range_m: f64,
    /// Maximum LiDAR range, m.
    pub lidar_max_range_m: f64,
    /// LiDAR range noise, m. 0.01.
    pub lidar_sigma_m: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            pose_sigma_m: 0.01,
            yaw_sigma_rad: 0.005,
            velocity_sigma_mps: 0.02,
            force_sigma_n: 0.1,
            length_sigma_m: 0.002,
            direction_sigma_rad: 0.02,
            length_rate_sigma_mps: 0.01,
            gyro_sigma_radps: 0.01,
            tag_enabled: true,
            tag_sigma_m: 0.03,
            tag_detection_prob: 0.9,
            lidar_hz: 10.0,
            lidar_beams: 360,
            lidar_min_range_m: 0.1,
            lidar_max_range_m: 12.0,
            lidar_sigma_m: 0.01,
        }
    }
}

/// The whole simulation's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Fixed step, s. 0.02: the paper's 50 Hz.
    pub step_s: f64,
    /// Random seed: the same seed gives the same run.
    pub seed: u64,
    /// The robot.
    pub robot: RobotParams,
    /// The leash.
    pub leash: LeashParams,
    /// The person.
    pub person: PersonParams,
    /// The sensors.
    pub sensors: SensorParams,
    /// Other people walking through the world (none by default).
    pub crowd: Vec<crate::crowd::Pedestrian>,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            step_s: 0.02,
            seed: 1,
            robot: RobotParams::default(),
            leash: LeashParams::default(),
            person: PersonParams::default(),
            sensors: SensorParams::default(),
            crowd: Vec::new(),
        }
    }
}

/// Checks `value` is finite and within `[lo, hi]`.
fn check(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), SimError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(SimError::Parameter {
            field: field.to_owned(),
            message: format!("{value} is not within [{lo}, {hi}]"),
        })
    }
}

impl SimParams {
    /// Checks every parameter, naming the first bad one (e.g. `person.reaction_delay_s`).
    pub fn validate(&self) -> Result<(), SimError> {
        let inf = f64::INFINITY;
        check("step_s", self.step_s, 1e-4, 0.1)?;
        let r = &self.robot;
        for (name, v, lo, hi) in [
            ("robot.radius_m", r.radius_m, 0.05, 2.0),
            ("robot.tracking_lag_s", r.tracking_lag_s, 1e-3, 5.0),
            ("robot.accel_x_mps2", r.accel_x_mps2, 1e-3, 20.0),
            ("robot.accel_y_mps2", r.accel_y_mps2, 1e-3, 20.0),
            ("robot.accel_wz_radps2", r.accel_wz_radps2, 1e-3, 50.0),
            ("robot.max_vx_mps", r.max_vx_mps, 0.0, 5.0),
            ("robot.max_vy_mps", r.max_vy_mps, 0.0, 5.0),
            ("robot.max_wz_radps", r.max_wz_radps, 0.0, 10.0),
            ("robot.tension_memory_s", r.tension_memory_s, 1e-3, 60.0),
            ("robot.longitudinal_loss", r.longitudinal_loss, 0.0, 1.0),
            ("robot.lateral_loss", r.lateral_loss, 0.0, 1.0),
            ("robot.yaw_per_lateral_n", r.yaw_per_lateral_n, 0.0, 1.0),
            ("robot.loss_exponent", r.loss_exponent, 0.5, 3.0),
            ("robot.gait_ripple_mps", r.gait_ripple_mps, 0.0, 0.5),
            ("robot.gait_hz", r.gait_hz, 0.0, 10.0),
            ("robot.process_noise", r.process_noise, 0.0, 1.0),
            ("robot.stand_hold_n", r.stand_hold_n, 0.0, 1000.0),
        ] {
            check(name, v, lo, hi)?;
        }
        let l = &self.leash;
        for (name, v, lo, hi) in [
            ("leash.attach_x_m", l.attach_x_m, -2.0, 2.0),
            ("leash.attach_y_m", l.attach_y_m, -2.0, 2.0),
            ("leash.attach_height_m", l.attach_height_m, 0.0, 2.0),
            ("leash.hand_height_m", l.hand_height_m, 0.0, 2.5),
            ("leash.min_length_m", l.min_length_m, 0.1, 10.0),
            ("leash.max_length_m", l.max_length_m, l.min_length_m, 10.0),
            ("leash.bandwidth_hz", l.bandwidth_hz, 0.1, 200.0),
            ("leash.current_limit_a", l.current_limit_a, 0.0, 100.0),
            ("leash.newtons_per_amp", l.newtons_per_amp, 0.01, 100.0),
            ("leash.reel_speed_mps", l.reel_speed_mps, 0.01, 10.0),
            (
                "leash.motor_bandwidth_hz",
                l.motor_bandwidth_hz,
                0.1,
                1000.0,
            ),
            ("leash.friction_n", l.friction_n, 0.0, 20.0),
            (
                "leash.end_stop_stiffness_npm",
                l.end_stop_stiffness_npm,
                0.0,
                1e5,
            ),
        ] {
            check(name, v, lo, hi)?;
        }
        self.person.validate()?;
        let s = &self.sensors;
        for (name, v, lo, hi) in [
            ("sensors.pose_sigma_m", s.pose_sigma_m, 0.0, 1.0),
            ("sensors.yaw_sigma_rad", s.yaw_sigma_rad, 0.0, 1.0),
            ("sensors.velocity_sigma_mps", s.velocity_sigma_mps, 0.0, 1.0),
            ("sensors.force_sigma_n", s.force_sigma_n, 0.0, 10.0),
            ("sensors.length_sigma_m", s.length_sigma_m, 0.0, 1.0),
            (
                "sensors.direction_sigma_rad",
                s.direction_sigma_rad,
                0.0,
                1.0,
            ),
            ("sensors.tag_sigma_m", s.tag_sigma_m, 0.0, 1.0),
            ("sensors.tag_detection_prob", s.tag_detection_prob, 0.0, 1.0),
            ("sensors.lidar_hz", s.lidar_hz, 0.0, 100.0),
            ("sensors.lidar_beams", s.lidar_beams as f64, 1.0, 10_000.0),
            ("sensors.lidar_min_range_m", s.lidar_min_range_m, 0.0, inf),
            (
                "sensors.lidar_max_range_m",
                s.lidar_max_range_m,
                s.lidar_min_range_m,
                100.0,
            ),
            ("sensors.lidar_sigma_m", s.lidar_sigma_m, 0.0, 1.0),
        ] {
            check(name, v, lo, hi)?;
        }
        for (i, p) in self.crowd.iter().enumerate() {
            p.validate(i)?;
        }
        Ok(())
    }
}

impl PersonParams {
    /// Checks the person's parameters, naming the first bad one.
    pub fn validate(&self) -> Result<(), SimError> {
        let p = self;
        for (name, v, lo, hi) in [
            (
                "person.comfortable_speed_mps",
                p.comfortable_speed_mps,
                0.1,
                2.5,
            ),
            ("person.threshold_n", p.threshold_n, 0.0, 20.0),
            (
                "person.comfortable_tension_n",
                p.comfortable_tension_n,
                p.threshold_n + 0.1,
                40.0,
            ),
            (
                "person.pickup_n",
                p.pickup_n,
                0.05,
                p.comfortable_tension_n - p.threshold_n,
            ),
            ("person.max_speed_ratio", p.max_speed_ratio, 1.01, 3.0),
            ("person.reaction_delay_s", p.reaction_delay_s, 0.0, 2.0),
            ("person.tension_memory_s", p.tension_memory_s, 1e-3, 10.0),
            ("person.speed_lag_s", p.speed_lag_s, 1e-3, 10.0),
            ("person.accel_mps2", p.accel_mps2, 0.01, 10.0),
            ("person.decel_mps2", p.decel_mps2, 0.01, 10.0),
            ("person.turn_time_s", p.turn_time_s, 1e-3, 10.0),
            ("person.fatigue_fraction", p.fatigue_fraction, 0.0, 0.5),
            ("person.fatigue_time_s", p.fatigue_time_s, 1.0, 1e6),
            ("person.cadence_hz", p.cadence_hz, 0.5, 4.0),
            ("person.step_ripple", p.step_ripple, 0.0, 0.5),
            ("person.sway_mps", p.sway_mps, 0.0, 0.5),
            ("person.noise", p.noise, 0.0, 2.0),
            ("person.radius_m", p.radius_m, 0.05, 1.0),
        ] {
            check(name, v, lo, hi)?;
        }
        Ok(())
    }

    /// The person in one line.
    pub fn describe(&self) -> String {
        format!(
            "{}: comfortable {:.2} m/s from {:.1} N up to {:.1} N (threshold {:.1} N, hurried up to \
             x{:.2}), delay {:.2} s, memory {:.2} s, turn {:.2} s, accel {:.2}/{:.2} m/s², fatigue {:.0} % over {:.0} min, \
             cadence {:.2} Hz",
            self.id,
            self.comfortable_speed_mps,
            self.threshold_n + self.pickup_n,
            self.comfortable_tension_n,
            self.threshold_n,
            self.max_speed_ratio,
            self.reaction_delay_s,
            self.tension_memory_s,
            self.turn_time_s,
            self.accel_mps2,
            self.decel_mps2,
            self.fatigue_fraction * 100.0,
            self.fatigue_time_s / 60.0,
            self.cadence_hz
        )
    }
}
