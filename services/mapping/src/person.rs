//! Locating the guided person, as the paper does: from the taut leash, x_h = x_a + l e_l, where x_a is
//! the leash's attachment point on the robot, l the horizontal leash length (encoder length times the
//! cosine of the IMU pitch) and e_l the horizontal leash direction (IMU yaw plus the robot's heading);
//! fused with the torso tag when it is seen. The velocity is the state of a constant-velocity Kalman filter
//! (a filtered derivative with a covariance), never a raw difference.
//!
//! A slack leash gives no fix: its direction and length then say nothing about where the hand is. The
//! filter then predicts, its covariance grows and the reported quality falls.

pub use bvip_types::{LeashReading, Pose, Twist};
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

/// Where the leash leaves the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeashMount {
    /// Attachment point in the robot's body frame, m.
    pub attach_x_m: f64,
    /// Attachment point, lateral, m.
    pub attach_y_m: f64,
}

/// A position measurement of the person with its covariance (map frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Position, m.
    pub position: Vector2<f64>,
    /// Covariance, m².
    pub covariance: Matrix2<f64>,
}

/// Noise of the measurements the locator combines. Defaults: the simulated sensors' (bvip-sim
/// `SensorParams`), which follow common hardware (see there).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FixNoise {
    /// Length encoder, m (1 σ).
    pub length_sigma_m: f64,
    /// Direction IMU, rad (1 σ, yaw and pitch).
    pub direction_sigma_rad: f64,
    /// Robot position, m (1 σ).
    pub robot_sigma_m: f64,
    /// Torso tag, m (1 σ).
    pub tag_sigma_m: f64,
    /// The hand is not the torso: spread between the leash's end and the body centre, m (1 σ).
    pub hand_offset_sigma_m: f64,
    /// Odometry velocity, m/s (1 σ per component).
    pub odometry_sigma_mps: f64,
    /// Encoder length rate, m/s (1 σ).
    pub length_rate_sigma_mps: f64,
    /// Leash gyro, rad/s (1 σ).
    pub gyro_sigma_radps: f64,
    /// The hand moves about the body centre as the person steps, m/s (1 σ).
    pub hand_motion_sigma_mps: f64,
}

impl Default for FixNoise {
    fn default() -> Self {
        Self {
            length_sigma_m: 0.002,
            direction_sigma_rad: 0.02,
            robot_sigma_m: 0.01,
            tag_sigma_m: 0.03,
            hand_offset_sigma_m: 0.01,
            odometry_sigma_mps: 0.02,
            length_rate_sigma_mps: 0.01,
            gyro_sigma_radps: 0.01,
            hand_motion_sigma_mps: 0.02,
        }
    }
}

/// x_h = x_a + l e_l from a taut leash; `None` when slack or the reading is not finite.
pub fn fix_from_leash(
    robot: &Pose,
    mount: &LeashMount,
    leash: &LeashReading,
    noise: &FixNoise,
) -> Option<Fix> {
    let finite = [
        robot.x,
        robot.y,
        robot.yaw,
        leash.length_m,
        leash.yaw_rad,
        leash.pitch_rad,
    ]
    .iter()
    .all(|v| v.is_finite());
    if leash.slack || !finite || leash.length_m <= 0.0 {
        return None;
    }
    let (s, c) = robot.yaw.sin_cos();
    let attach = Vector2::new(
        robot.x + c * mount.attach_x_m - s * mount.attach_y_m,
        robot.y + s * mount.attach_x_m + c * mount.attach_y_m,
    );
    let l = leash.length_m * leash.pitch_rad.cos();
    let heading = robot.yaw + leash.yaw_rad;
    let e = Vector2::new(heading.cos(), heading.sin());
    let n = Vector2::new(-e.y, e.x);
    // Along the leash: encoder noise and the pitch's effect on the horizontal length; across it: the
    // yaw error times the length.
    let radial = noise.length_sigma_m.powi(2)
        + (leash.length_m * leash.pitch_rad.sin() * noise.direction_sigma_rad).powi(2)
        + noise.hand_offset_sigma_m.powi(2);
    let tangential = (l * noise.direction_sigma_rad).powi(2) + noise.hand_offset_sigma_m.powi(2);
    let covariance = e * e.transpose() * radial
        + n * n.transpose() * tangential
        + Matrix2::identity() * noise.robot_sigma_m.powi(2);
    Some(Fix {
        position: attach + e * l,
        covariance,
    })
}

/// The person's velocity from the taut leash: the attachment point's velocity plus the leash's rates,
/// v_h = v_a + (dl/dt) e_l + l (dφ/dt) n, with l the horizontal length and φ the leash's yaw in the map.
/// `None` when slack or a reading is not finite.
pub fn velocity_from_leash(
    robot: &Pose,
    twist: &Twist,
    mount: &LeashMount,
    leash: &LeashReading,
    noise: &FixNoise,
) -> Option<Fix> {
    let inputs = [
        robot.yaw,
        twist.vx,
        twist.vy,
        twist.wz,
        leash.length_m,
        leash.yaw_rad,
        leash.pitch_rad,
        leash.length_rate_mps,
        leash.yaw_rate_radps,
    ];
    let cos_pitch = leash.pitch_rad.cos();
    if leash.slack
        || !inputs.iter().all(|v| v.is_finite())
        || leash.length_m <= 0.0
        || cos_pitch < 0.1
    {
        return None;
    }
    let (s, c) = robot.yaw.sin_cos();
    let robot_velocity = Vector2::new(c * twist.vx - s * twist.vy, s * twist.vx + c * twist.vy);
    let arm = Vector2::new(
        c * mount.attach_x_m - s * mount.attach_y_m,
        s * mount.attach_x_m + c * mount.attach_y_m,
    );
    let attach_velocity = robot_velocity + Vector2::new(-arm.y, arm.x) * twist.wz;
    let l = leash.length_m * cos_pitch;
    // The hand stays at its height: the horizontal length changes by dL / cos(pitch).
    let l_rate = leash.length_rate_mps / cos_pitch;
    let heading = robot.yaw + leash.yaw_rad;
    let e = Vector2::new(heading.cos(), heading.sin());
    let n = Vector2::new(-e.y, e.x);
    let velocity = attach_velocity + e * l_rate + n * (l * leash.yaw_rate_radps);
    let along = (noise.length_rate_sigma_mps / cos_pitch).powi(2);
    let across =
        (l * noise.gyro_sigma_radps).powi(2) + (l_rate * noise.direction_sigma_rad).powi(2);
    let covariance = e * e.transpose() * along
        + n * n.transpose() * across
        + Matrix2::identity()
            * (noise.odometry_sigma_mps.powi(2)
                + (arm.norm() * noise.odometry_sigma_mps).powi(2)
                + noise.hand_motion_sigma_mps.powi(2));
    Some(Fix {
        position: velocity,
        covariance,
    })
}

/// Folds one leash reading into `filter`: the position fix, then, if it was accepted, the velocity
/// from the leash's rates. True when the position fix was accepted; a slack or broken reading folds in
/// nothing (the filter only predicts).
pub fn fold_leash(
    filter: &mut PersonFilter,
    robot: &Pose,
    twist: &Twist,
    mount: &LeashMount,
    leash: &LeashReading,
    noise: &FixNoise,
) -> bool {
    let fixed = fix_from_leash(robot, mount, leash, noise).is_some_and(|fix| filter.update(&fix));
    if fixed && let Some(v) = velocity_from_leash(robot, twist, mount, leash, noise) {
        filter.update_velocity(&v);
    }
    fixed
}

/// The torso tag's position (robot body frame) in the map frame.
pub fn fix_from_tag(robot: &Pose, tag_body_m: (f64, f64), noise: &FixNoise) -> Option<Fix> {
    if !(tag_body_m.0.is_finite() && tag_body_m.1.is_finite()) {
        return None;
    }
    let (s, c) = robot.yaw.sin_cos();
    let position = Vector2::new(
        robot.x + c * tag_body_m.0 - s * tag_body_m.1,
        robot.y + s * tag_body_m.0 + c * tag_body_m.1,
    );
    let var = noise.tag_sigma_m.powi(2) + noise.robot_sigma_m.powi(2);
    Some(Fix {
        position,
        covariance: Matrix2::identity() * var,
    })
}

/// Chi-square bound (2 degrees of freedom, 99.9 %) beyond which a fix is an outlier.
pub const GATE_CHI2: f64 = 13.8;

/// Constant-velocity Kalman filter of the person's position and velocity (map frame).
#[derive(Debug, Clone)]
pub struct PersonFilter {
    /// State: x, y (m), vx, vy (m/s).
    state: Vector4<f64>,
    /// State covariance.
    covariance: Matrix4<f64>,
    /// White acceleration noise, (m/s²)² per s: how fast the person may change velocity.
    accel_psd: f64,
    initialised: bool,
    /// Time since the last accepted fix, s.
    since_fix_s: f64,
    rejected: u64,
}

impl PersonFilter {
    /// A filter whose velocity may change with white acceleration of spectral density `accel_psd`
    /// ((m/s²)²/Hz).
    pub fn new(accel_psd: f64) -> Self {
        Self {
            state: Vector4::zeros(),
            covariance: Matrix4::identity() * 1e3,
            accel_psd,
            initialised: false,
            since_fix_s: f64::INFINITY,
            rejected: 0,
        }
    }

    /// Advances the estimate by `dt_s`.
    pub fn predict(&mut self, dt_s: f64) {
        if !(self.initialised && dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let f = Matrix4::new(
            1.0, 0.0, dt_s, 0.0, //
            0.0, 1.0, 0.0, dt_s, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0,
        );
        let q = self.accel_psd;
        let (t2, t3) = (dt_s * dt_s / 2.0, dt_s * dt_s * dt_s / 3.0);
        let qm = Matrix4::new(
            t3, 0.0, t2, 0.0, //
            0.0, t3, 0.0, t2, //
            t2, 0.0, dt_s, 0.0, //
            0.0, t2, 0.0, dt_s,
        ) * q;
        self.state = f * self.state;
        self.covariance = f * self.covariance * f.transpose() + qm;
        self.since_fix_s += dt_s;
    }

    /// Folds in a velocity measurement (`fix.position` holds the velocity, m/s); false when rejected.
    pub fn update_velocity(&mut self, fix: &Fix) -> bool {
        if !self.initialised {
            return false;
        }
        let h = Matrix2x4::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        self.correct(&h, fix, false)
    }

    /// Folds in a position fix; returns false when it was rejected as an outlier.
    pub fn update(&mut self, fix: &Fix) -> bool {
        if !self.initialised {
            self.state = Vector4::new(fix.position.x, fix.position.y, 0.0, 0.0);
            self.covariance = Matrix4::zeros();
            self.covariance
                .fixed_view_mut::<2, 2>(0, 0)
                .copy_from(&fix.covariance);
            self.covariance[(2, 2)] = 1.0;
            self.covariance[(3, 3)] = 1.0;
            self.initialised = true;
            self.since_fix_s = 0.0;
            return true;
        }
        let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        self.correct(&h, fix, true)
    }

    /// The Kalman correction with measurement matrix `h`; a position fix refreshes the track's age.
    fn correct(&mut self, h: &Matrix2x4<f64>, fix: &Fix, is_position: bool) -> bool {
        let h = *h;
        let innovation = fix.position - h * self.state;
        let s = h * self.covariance * h.transpose() + fix.covariance;
        let Some(s_inv) = s.try_inverse() else {
            self.rejected += 1;
            return false;
        };
        if (innovation.transpose() * s_inv * innovation)[(0, 0)] > GATE_CHI2
            && self.since_fix_s < 1.0
        {
            // An outlier while the track is fresh; after a second without fixes, any fix re-acquires.
            self.rejected += 1;
            return false;
        }
        let k = self.covariance * h.transpose() * s_inv;
        self.state += k * innovation;
        let i_kh = Matrix4::identity() - k * h;
        // Joseph form keeps the covariance symmetric and positive.
        self.covariance =
            i_kh * self.covariance * i_kh.transpose() + k * fix.covariance * k.transpose();
        if is_position {
            self.since_fix_s = 0.0;
        }
        true
    }

    /// True once a first fix arrived.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Position estimate, m.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.state[0], self.state[1])
    }

    /// Velocity estimate, m/s.
    pub fn velocity(&self) -> Vector2<f64> {
        Vector2::new(self.state[2], self.state[3])
    }

    /// Position covariance, m².
    pub fn position_covariance(&self) -> Matrix2<f64> {
        self.covariance.fixed_view::<2, 2>(0, 0).into_owned()
    }

    /// Velocity covariance, (m/s)².
    pub fn velocity_covariance(&self) -> Matrix2<f64> {
        self.covariance.fixed_view::<2, 2>(2, 2).into_owned()
    }

    /// Quality in [0, 1]: 1 right after a fix, falling to 0 over two seconds without one.
    pub fn quality(&self) -> f64 {
        if !self.initialised {
            return 0.0;
        }
        (1.0 - self.since_fix_s / 2.0).clamp(0.0, 1.0)
    }

    /// Fixes rejected as outliers so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MOUNT: LeashMount = LeashMount {
        attach_x_m: -0.25,
        attach_y_m: 0.0,
    };
    fn noise() -> FixNoise {
        FixNoise::default()
    }

    fn taut(yaw_rad: f64, length_m: f64) -> LeashReading {
        LeashReading {
            tension_n: 5.0,
            length_m,
            yaw_rad,
            pitch_rad: 0.0,
            ..LeashReading::default()
        }
    }

    #[test]
    fn leash_fix_is_attachment_plus_length_along_the_direction() {
        let robot = Pose {
            x: 1.0,
            y: 2.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        // Leash straight behind the robot, which faces +y: the person is below it.
        let fix =
            fix_from_leash(&robot, &MOUNT, &taut(std::f64::consts::PI, 1.5), &noise()).unwrap();
        assert!((fix.position.x - 1.0).abs() < 1e-9);
        assert!((fix.position.y - (2.0 - 0.25 - 1.5)).abs() < 1e-9);
        // Across the leash (x here) the uncertainty is the yaw error times the length: larger than along it.
        assert!(fix.covariance[(0, 0)] > fix.covariance[(1, 1)]);
        // Pitched up by 60°, the horizontal length halves.
        let pitched = LeashReading {
            pitch_rad: std::f64::consts::FRAC_PI_3,
            ..taut(std::f64::consts::PI, 2.0)
        };
        let fix = fix_from_leash(&robot, &MOUNT, &pitched, &noise()).unwrap();
        assert!((fix.position.y - (2.0 - 0.25 - 1.0)).abs() < 1e-9);
    }

    #[test]
    fn slack_or_broken_readings_give_no_fix() {
        let robot = Pose::default();
        assert!(
            fix_from_leash(
                &robot,
                &MOUNT,
                &LeashReading {
                    slack: true,
                    ..taut(3.0, 1.0)
                },
                &noise()
            )
            .is_none()
        );
        assert!(fix_from_leash(&robot, &MOUNT, &taut(f64::NAN, 1.0), &noise()).is_none());
        assert!(
            fix_from_leash(
                &Pose {
                    x: f64::INFINITY,
                    ..robot
                },
                &MOUNT,
                &taut(3.0, 1.0),
                &noise()
            )
            .is_none()
        );
        assert!(fix_from_tag(&robot, (f64::NAN, 0.0), &noise()).is_none());
    }

    #[test]
    fn filter_estimates_velocity_and_rejects_outliers() {
        let mut f = PersonFilter::new(0.05);
        assert_eq!(f.quality(), 0.0);
        let fix = |x: f64| Fix {
            position: Vector2::new(x, 0.0),
            covariance: Matrix2::identity() * 1e-4,
        };
        for k in 0..250 {
            f.predict(0.02);
            f.update(&fix(0.8 * 0.02 * k as f64));
        }
        assert!((f.velocity().x - 0.8).abs() < 0.02, "{}", f.velocity());
        assert!(f.velocity().y.abs() < 0.02);
        assert!(f.quality() > 0.99);
        // A 5 m jump is an outlier while the track is fresh.
        f.predict(0.02);
        assert!(!f.update(&fix(10.0)));
        assert_eq!(f.rejected(), 1);
        // Without fixes the estimate coasts and quality falls.
        for _ in 0..100 {
            f.predict(0.02);
        }
        assert!(f.quality() < 0.01);
        assert!(f.position_covariance()[(0, 0)] > 1e-4);
    }
}
