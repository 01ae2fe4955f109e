//! The quadruped: a locomotion controller tracking the commanded body twist, slowed by the leash's pull
//! in a history-, direction- and magnitude-dependent way, with gait ripple and process noise. Standing
//! (a zero command held, the controller at rest), its stance holds its place against a moderate pull.

use crate::noise::Noise;
use crate::params::RobotParams;
use crate::{Twist, rate_limit, wrap_angle};

/// How long a zero command must be held, with the controller at rest, before the robot stands in its
/// stance (and no longer walks in place), s: about a gait cycle at 2 Hz.
pub const STANCE_SETTLE_S: f64 = 0.5;

/// Below this the controller's twist is at rest, m/s and rad/s.
const AT_REST: f64 = 1e-3;

/// What the robot's body does from step to step (the simulator's truth).
#[derive(Debug, Clone, Default)]
pub struct Robot {
    /// Twist the locomotion controller has reached (before the pull's losses), body frame.
    controller: Twist,
    /// Pull on the robot in the body frame, low-pass filtered by the tension memory, N.
    felt_force_n: (f64, f64),
    /// Velocity process noise state (Ornstein-Uhlenbeck), body frame.
    noise: Twist,
    /// Gait phase, rad.
    gait_phase: f64,
    /// How long the command has been zero, s.
    zero_command_s: f64,
    /// The twist the body actually moves with, body frame (m/s, rad/s).
    pub twist: Twist,
}

impl Robot {
    /// Advances `dt_s`: tracks `command` (body twist) under `pull_body_n`, the leash force on the robot in
    /// its body frame (N).
    pub fn step(
        &mut self,
        p: &RobotParams,
        dt_s: f64,
        command: Twist,
        pull_body_n: (f64, f64),
        noise: &mut Noise,
    ) {
        let target = Twist {
            vx: command.vx.clamp(-p.max_vx_mps, p.max_vx_mps),
            vy: command.vy.clamp(-p.max_vy_mps, p.max_vy_mps),
            wz: command.wz.clamp(-p.max_wz_radps, p.max_wz_radps),
        };
        let lag = dt_s / p.tracking_lag_s.max(dt_s);
        let c = &mut self.controller;
        c.vx = rate_limit(c.vx, c.vx + (target.vx - c.vx) * lag, p.accel_x_mps2 * dt_s);
        c.vy = rate_limit(c.vy, c.vy + (target.vy - c.vy) * lag, p.accel_y_mps2 * dt_s);
        c.wz = rate_limit(
            c.wz,
            c.wz + (target.wz - c.wz) * lag,
            p.accel_wz_radps2 * dt_s,
        );

        // The controller integrates recent pulls: the loss follows a filtered force, not the present one.
        let memory = (dt_s / p.tension_memory_s).min(1.0);
        self.felt_force_n.0 += (pull_body_n.0 - self.felt_force_n.0) * memory;
        self.felt_force_n.1 += (pull_body_n.1 - self.felt_force_n.1) * memory;
        let (fx, fy) = self.felt_force_n;
        let law = |f: f64, k: f64| k * f.signum() * f.abs().powf(p.loss_exponent);
        // A pull along +x speeds the body forward, one along -x holds it back; lateral likewise.
        let dvx = law(fx, p.longitudinal_loss);
        let dvy = law(fy, p.lateral_loss);
        // A sideways pull at a rear attachment point turns the body away from it.
        let dwz = -p.yaw_per_lateral_n * fy;

        self.gait_phase = wrap_angle(self.gait_phase + std::f64::consts::TAU * p.gait_hz * dt_s);
        let ripple = p.gait_ripple_mps * self.gait_phase.sin();
        let sway = 0.5 * p.gait_ripple_mps * (0.5 * self.gait_phase).sin();

        let decay = (dt_s / 0.5).min(1.0);
        let kick = p.process_noise * dt_s.sqrt();
        self.noise.vx += -self.noise.vx * decay + kick * noise.gauss();
        self.noise.vy += -self.noise.vy * decay + kick * noise.gauss();
        self.noise.wz += -self.noise.wz * decay + kick * noise.gauss();

        let zero = target.vx == 0.0 && target.vy == 0.0 && target.wz == 0.0;
        self.zero_command_s = if zero {
            self.zero_command_s + dt_s
        } else {
            0.0
        };
        let standing = self.zero_command_s >= STANCE_SETTLE_S
            && c.vx.abs().max(c.vy.abs()).max(c.wz.abs()) < AT_REST
            && fx.hypot(fy) < p.stand_hold_n;
        // The noise is drawn all the same, so that a run's random sequence does not depend on it.
        self.twist = if standing {
            Twist::default()
        } else {
            Twist {
                vx: c.vx + dvx + ripple * (c.vx.abs() > 0.05) as u8 as f64 + self.noise.vx,
                vy: c.vy + dvy + sway * (c.vx.abs() > 0.05) as u8 as f64 + self.noise.vy,
                wz: c.wz + dwz + self.noise.wz,
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far the body moves forward (body x) in `seconds` under `command` and `pull_n` along x.
    fn drift_m(command: Twist, pull_n: f64, seconds: f64) -> f64 {
        let p = RobotParams::default();
        let mut robot = Robot::default();
        let mut noise = Noise::new(7);
        let dt_s = 0.02;
        let mut x = 0.0;
        for _ in 0..(seconds / dt_s) as usize {
            robot.step(&p, dt_s, command, (pull_n, 0.0), &mut noise);
            x += robot.twist.vx * dt_s;
        }
        x
    }

    #[test]
    fn a_standing_robot_holds_its_place_against_the_hold_tension_but_not_a_hard_drag() {
        let stand = Twist::default();
        // The tension loop's hold, 1-2 N from behind, for 20 s: not a centimetre.
        for pull_n in [-1.0, -2.0] {
            let d = drift_m(stand, pull_n, 20.0);
            assert!(d.abs() < 0.01, "{pull_n} N: {d} m");
        }
        // A drag past the stance's hold moves it.
        let d = drift_m(stand, -40.0, 5.0);
        assert!(d < -0.5, "{d} m");
        // Walking, the pull slows it as the RDM learns: 20 N from behind costs speed.
        let walk = Twist {
            vx: 0.8,
            ..Twist::default()
        };
        let (free, held) = (drift_m(walk, 0.0, 10.0), drift_m(walk, -20.0, 10.0));
        assert!(held < free - 0.5, "{held} m against {free} m");
    }
}
