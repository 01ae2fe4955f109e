//! The motorized leash: a motor on the robot reels the line and tracks a target tension with its own
//! bandwidth and current limit. The line is taut only when the person is at least the reeled length away;
//! closer, it is slack and carries no tension while the motor reels in the slack.

use crate::params::LeashParams;

/// The leash's state (the simulator's truth).
#[derive(Debug, Clone)]
pub struct Leash {
    /// Reeled-out length, m.
    pub length_m: f64,
    /// Tension the motor produces when the line is taut, N.
    pub motor_tension_n: f64,
    /// Tension in the line, N (0 when slack).
    pub tension_n: f64,
    /// True when the line is slack.
    pub slack: bool,
    /// Motor current, A.
    current_a: f64,
}

/// How the leash motor is driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The motor's own tension loop tracks this tension, N, with the leash's `bandwidth_hz`.
    Tension(f64),
    /// Raw motor current, A (an outer tension loop, like the gateway's, closes the loop on the force
    /// sensor); the spool's friction and the motor's mechanical lag act on it.
    Current(f64),
}

impl Leash {
    /// A leash reeled out to `length_m`, slack, motor idle.
    pub fn new(p: &LeashParams, length_m: f64) -> Self {
        Self {
            length_m: length_m.clamp(p.min_length_m, p.max_length_m),
            motor_tension_n: 0.0,
            tension_n: 0.0,
            slack: true,
            current_a: 0.0,
        }
    }

    /// Motor current, A.
    pub fn motor_current_a(&self) -> f64 {
        self.current_a
    }

    /// Advances `dt_s` with the motor driven by `drive`, the line's far end `distance_m` from the
    /// attachment point and the length capped at `target_length_m` (0 or less: no cap below the maximum).
    pub fn step(
        &mut self,
        p: &LeashParams,
        dt_s: f64,
        drive: Drive,
        target_length_m: f64,
        distance_m: f64,
    ) {
        let max_tension = p.max_tension_n();
        match drive {
            Drive::Tension(target_tension_n) => {
                let target = if target_tension_n.is_finite() {
                    target_tension_n.clamp(0.0, max_tension)
                } else {
                    0.0
                };
                let alpha = 1.0 - (-std::f64::consts::TAU * p.bandwidth_hz * dt_s).exp();
                self.motor_tension_n += (target - self.motor_tension_n) * alpha;
                self.current_a = self.motor_tension_n / p.newtons_per_amp;
            }
            Drive::Current(current_a) => {
                let i = if current_a.is_finite() {
                    current_a.clamp(0.0, p.current_limit_a)
                } else {
                    0.0
                };
                self.current_a = i;
                // Torque through the spool, less the gear's friction, with the motor's mechanical lag.
                let produced = (i * p.newtons_per_amp - p.friction_n).max(0.0);
                let alpha = 1.0 - (-std::f64::consts::TAU * p.motor_bandwidth_hz * dt_s).exp();
                self.motor_tension_n += (produced - self.motor_tension_n) * alpha;
            }
        }

        let cap = length_cap(p, target_length_m);
        if distance_m >= self.length_m {
            self.pull_out(cap, distance_m);
        } else {
            // Slack: the motor reels in, as fast as its torque allows.
            let reel = p.reel_speed_mps * (self.motor_tension_n / 2.0).min(1.0) * dt_s;
            self.length_m = (self.length_m - reel).max(distance_m.max(p.min_length_m));
        }
        if self.length_m > cap {
            self.length_m = (self.length_m - p.reel_speed_mps * dt_s).max(cap);
        }
        self.slack = distance_m < self.length_m - 1e-6;
        self.tension_n = if self.slack {
            0.0
        } else {
            let stretch = (distance_m - self.length_m).max(0.0);
            // The clutch slips at the current limit: the line never pulls harder than the motor can.
            (self.motor_tension_n + p.end_stop_stiffness_npm * stretch).min(max_tension)
        };
    }

    /// Pays out line to a far end now `distance_m` away if the person has pulled it further than the
    /// reeled length (the length capped by `target_length_m` as in [`Leash::step`]); tension and slack stay
    /// those of the last step. The line's length at the end of a step, as its encoder reads it.
    pub fn pay_out(&mut self, p: &LeashParams, target_length_m: f64, distance_m: f64) {
        if distance_m >= self.length_m {
            self.pull_out(length_cap(p, target_length_m), distance_m);
        }
    }

    /// The person pulls line out against the motor, up to the cap.
    fn pull_out(&mut self, cap_m: f64, distance_m: f64) {
        self.length_m = distance_m.min(cap_m).max(self.length_m.min(cap_m));
    }
}

/// The longest length the motor lets out for a target of `target_length_m` (0 or less: the maximum).
fn length_cap(p: &LeashParams, target_length_m: f64) -> f64 {
    if target_length_m.is_finite() && target_length_m > 0.0 {
        target_length_m.clamp(p.min_length_m, p.max_length_m)
    } else {
        p.max_length_m
    }
}
