//! From bus messages to the models' input rows, derived exactly as the training datasets derive them
//! (`bvip_sim::protocol`; columns in `bvip_sim::dataset`):
//!
//! - HMP row `[v_h, F_h]`, map frame: the person's velocity, and the force on the person F_h = −F e_l,
//!   e_l the leash direction as a 3-D unit vector (IMU yaw in the body frame plus the robot's heading,
//!   IMU pitch), of which the horizontal part is taken.
//! - RDM row `[v_r, u_r, F_r]`, body frame: the robot's twist, the velocity command it is executing, and
//!   the force on the robot F_r = F (cos ψ_l, sin ψ_l) from the direction sensor's body-frame yaw.

use bvip_msgs as msgs;

/// A message field that cannot feed a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// A field the row needs is absent.
    #[error("{message}.{field} is missing")]
    Missing {
        /// Message type.
        message: &'static str,
        /// Field.
        field: &'static str,
    },
    /// A field is not finite.
    #[error("{message}.{field} is {value}: must be finite")]
    NotFinite {
        /// Message type.
        message: &'static str,
        /// Field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The tension is negative.
    #[error("LeashState.tension_n is {0} N: must be ≥ 0")]
    NegativeTension(f64),
}

fn finite(message: &'static str, field: &'static str, value: f64) -> Result<f64, FeatureError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(FeatureError::NotFinite {
            message,
            field,
            value,
        })
    }
}

/// Checks a robot state for what the rows need: pose yaw and body twist.
pub fn check_robot(robot: &msgs::RobotState) -> Result<(), FeatureError> {
    const M: &str = "RobotState";
    let pose = robot.pose.as_ref().ok_or(FeatureError::Missing {
        message: M,
        field: "pose",
    })?;
    let twist = robot.twist.as_ref().ok_or(FeatureError::Missing {
        message: M,
        field: "twist",
    })?;
    finite(M, "pose.x", pose.x)?;
    finite(M, "pose.y", pose.y)?;
    finite(M, "pose.yaw", pose.yaw)?;
    finite(M, "twist.vx", twist.vx)?;
    finite(M, "twist.vy", twist.vy)?;
    finite(M, "twist.wz", twist.wz)?;
    Ok(())
}

/// Checks a person state: its velocity.
pub fn check_human(human: &msgs::HumanState) -> Result<(), FeatureError> {
    const M: &str = "HumanState";
    let v = human.velocity.as_ref().ok_or(FeatureError::Missing {
        message: M,
        field: "velocity",
    })?;
    finite(M, "velocity.x", v.x)?;
    finite(M, "velocity.y", v.y)?;
    Ok(())
}

/// Checks a leash state: tension, direction.
pub fn check_leash(leash: &msgs::LeashState) -> Result<(), FeatureError> {
    const M: &str = "LeashState";
    let tension = finite(M, "tension_n", leash.tension_n)?;
    if tension < 0.0 {
        return Err(FeatureError::NegativeTension(tension));
    }
    finite(M, "yaw_rad", leash.yaw_rad)?;
    finite(M, "pitch_rad", leash.pitch_rad)?;
    Ok(())
}

/// Checks a velocity command: its twist and validity.
pub fn check_command(command: &msgs::VelocityCommand) -> Result<(), FeatureError> {
    const M: &str = "VelocityCommand";
    let twist = command.twist.as_ref().ok_or(FeatureError::Missing {
        message: M,
        field: "twist",
    })?;
    finite(M, "twist.vx", twist.vx)?;
    finite(M, "twist.vy", twist.vy)?;
    finite(M, "twist.wz", twist.wz)?;
    finite(M, "valid_for_s", command.valid_for_s)?;
    Ok(())
}

/// The force on the person F_h = −F e_l in the map frame, N, from the leash and the robot's heading.
pub fn force_on_human_map(leash: &msgs::LeashState, robot_yaw_rad: f64) -> (f64, f64) {
    let yaw = robot_yaw_rad + leash.yaw_rad;
    let horizontal = leash.tension_n * leash.pitch_rad.cos();
    (-horizontal * yaw.cos(), -horizontal * yaw.sin())
}

/// The force on the robot F_r = F e_l in the body frame, N.
pub fn force_on_robot_body(leash: &msgs::LeashState) -> (f64, f64) {
    let (s, c) = leash.yaw_rad.sin_cos();
    (leash.tension_n * c, leash.tension_n * s)
}

/// The HMP row: `[human_vx, human_vy, force_hx, force_hy]` (map frame). The messages must have passed
/// their checks.
pub fn hmp_row(
    human: &msgs::HumanState,
    robot: &msgs::RobotState,
    leash: &msgs::LeashState,
) -> [f32; 4] {
    let v = human.velocity.unwrap_or_default();
    let yaw = robot.pose.as_ref().map_or(0.0, |p| p.yaw);
    let (fx, fy) = force_on_human_map(leash, yaw);
    [v.x as f32, v.y as f32, fx as f32, fy as f32]
}

/// The RDM row: `[robot_vx, robot_vy, robot_wz, cmd_vx, cmd_vy, cmd_wz, force_rx, force_ry]` (body
/// frame). `command` is the twist being executed (zero when none is in force).
pub fn rdm_row(
    robot: &msgs::RobotState,
    command: &msgs::Twist2D,
    leash: &msgs::LeashState,
) -> [f32; 8] {
    let v = robot.twist.unwrap_or_default();
    let (fx, fy) = force_on_robot_body(leash);
    [
        v.vx as f32,
        v.vy as f32,
        v.wz as f32,
        command.vx as f32,
        command.vy as f32,
        command.wz as f32,
        fx as f32,
        fy as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn leash(tension_n: f64, yaw_rad: f64, pitch_rad: f64) -> msgs::LeashState {
        msgs::LeashState {
            tension_n,
            yaw_rad,
            pitch_rad,
            ..Default::default()
        }
    }

    #[test]
    fn forces_point_along_the_leash_in_their_frames() {
        // Leash straight behind the robot (body yaw π), robot heading +y: the person is at −y of the
        // robot and is pulled towards +y.
        let l = leash(10.0, std::f64::consts::PI, 0.0);
        let (fx, fy) = force_on_human_map(&l, FRAC_PI_2);
        assert!(fx.abs() < 1e-9 && (fy - 10.0).abs() < 1e-9, "{fx} {fy}");
        // On the robot the pull is backwards in its own frame.
        let (rx, ry) = force_on_robot_body(&l);
        assert!((rx + 10.0).abs() < 1e-9 && ry.abs() < 1e-9);
        // A pitched leash pulls the person less horizontally.
        let pitched = leash(10.0, 0.0, std::f64::consts::FRAC_PI_3);
        let (px, _) = force_on_human_map(&pitched, 0.0);
        assert!((px + 5.0).abs() < 1e-9, "{px}");
    }

    #[test]
    fn bad_fields_are_named() {
        let e = check_leash(&leash(f64::NAN, 0.0, 0.0)).unwrap_err();
        assert!(e.to_string().contains("tension_n"), "{e}");
        assert!(matches!(
            check_leash(&leash(-1.0, 0.0, 0.0)),
            Err(FeatureError::NegativeTension(_))
        ));
        let e = check_robot(&msgs::RobotState::default()).unwrap_err();
        assert_eq!(e.to_string(), "RobotState.pose is missing");
        let human = msgs::HumanState {
            velocity: Some(msgs::Vec2 {
                x: 0.0,
                y: f64::INFINITY,
            }),
            ..Default::default()
        };
        assert!(
            check_human(&human)
                .unwrap_err()
                .to_string()
                .contains("velocity.y")
        );
    }
}
