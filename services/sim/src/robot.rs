//! The quadruped: a locomotion controller tracking the commanded body twist, slowed by the leash's pull
//! in a history-, direction- and magnitude-dependent way, with gait ripple and process noise.

use crate::noise::Noise;
use crate::params::RobotParams;
use crate::{Twist, rate_limit, wrap_angle};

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

        self.twist = Twist {
            vx: c.vx + dvx + ripple * (c.vx.abs() > 0.05) as u8 as f64 + self.noise.vx,
            vy: c.vy + dvy + sway * (c.vx.abs() > 0.05) as u8 as f64 + self.noise.vy,
            wz: c.wz + dwz + self.noise.wz,
        };
    }
}
