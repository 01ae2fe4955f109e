//! A blindfolded person holding the leash: they move only because of the leash's pull, after a reaction
//! delay and with a memory of recent pulls. A light pull over their threshold sets them walking at their
//! own comfortable pace, which they keep under any pull up to their comfortable tension; a harder pull
//! hurries them, up to their fastest. They turn towards the pull with their own time constant and tire
//! slowly over minutes.

use std::collections::VecDeque;

use crate::noise::Noise;
use crate::params::PersonParams;
use crate::wrap_angle;

/// The person's state (the simulator's truth).
#[derive(Debug, Clone)]
pub struct Person {
    /// Position in the map frame, m.
    pub position_m: (f64, f64),
    /// Velocity in the map frame, m/s.
    pub velocity_mps: (f64, f64),
    /// Heading, rad.
    pub heading_rad: f64,
    /// Walking speed before ripple and sway, m/s.
    pub speed_mps: f64,
    /// Pull felt: the delayed force, low-pass filtered (map frame, N).
    felt_n: (f64, f64),
    /// Forces received, newest last, to apply the reaction delay.
    delay_line: VecDeque<(f64, f64)>,
    /// Phase of the gait, rad.
    gait_phase: f64,
    /// Time walked, s (for fatigue).
    elapsed_s: f64,
}

impl Person {
    /// A person standing at `position_m`, facing `heading_rad`.
    pub fn new(position_m: (f64, f64), heading_rad: f64) -> Self {
        Self {
            position_m,
            velocity_mps: (0.0, 0.0),
            heading_rad,
            speed_mps: 0.0,
            felt_n: (0.0, 0.0),
            delay_line: VecDeque::new(),
            gait_phase: 0.0,
            elapsed_s: 0.0,
        }
    }

    /// Comfortable speed now, after fatigue, m/s.
    pub fn comfortable_speed_now(&self, p: &PersonParams) -> f64 {
        p.comfortable_speed_mps
            * (1.0 - p.fatigue_fraction * (1.0 - (-self.elapsed_s / p.fatigue_time_s).exp()))
    }

    /// The speed a steady pull of `tension_n` leads this person to, fresh, m/s: zero up to their
    /// threshold; their own comfortable pace once the pull is `pickup_n` over it (95 % of it there),
    /// kept up to their comfortable tension; above that, hurried towards max_speed_ratio times it.
    ///
    /// The plateau is what makes a comfortable pace a property of the person rather than of the pull:
    /// a guide that pulls lightly lets them walk at it, whoever they are.
    pub fn steady_speed(p: &PersonParams, tension_n: f64) -> f64 {
        let excess = tension_n - p.threshold_n;
        if excess <= 0.0 {
            return 0.0;
        }
        // e^-3 ≈ 0.05: the pickup is where they reach 95 % of their pace.
        let picked_up = 1.0 - (-3.0 * excess / p.pickup_n).exp();
        let hurry_span_n = p.comfortable_tension_n - p.threshold_n;
        let hurry = ((tension_n - p.comfortable_tension_n).max(0.0) / hurry_span_n).tanh();
        p.comfortable_speed_mps * picked_up * (1.0 + (p.max_speed_ratio - 1.0) * hurry)
    }

    /// Advances `dt_s` under `force_n`, the leash's force on the person (map frame, N). Returns the
    /// velocity to move with; the world applies it (and stops the person at walls).
    pub fn step(
        &mut self,
        p: &PersonParams,
        dt_s: f64,
        force_n: (f64, f64),
        noise: &mut Noise,
    ) -> (f64, f64) {
        self.elapsed_s += dt_s;
        self.delay_line.push_back(force_n);
        let delay_steps = (p.reaction_delay_s / dt_s).round() as usize;
        let delayed = if self.delay_line.len() > delay_steps {
            self.delay_line.pop_front().unwrap_or_default()
        } else {
            (0.0, 0.0)
        };
        let memory = (dt_s / p.tension_memory_s).min(1.0);
        self.felt_n.0 += (delayed.0 - self.felt_n.0) * memory;
        self.felt_n.1 += (delayed.1 - self.felt_n.1) * memory;
        let felt = self.felt_n.0.hypot(self.felt_n.1);

        let fresh = Self::steady_speed(p, felt);
        let desired = fresh * self.comfortable_speed_now(p) / p.comfortable_speed_mps;
        let change = (desired - self.speed_mps) * (dt_s / p.speed_lag_s).min(1.0);
        let change = change.clamp(-p.decel_mps2 * dt_s, p.accel_mps2 * dt_s);
        self.speed_mps = (self.speed_mps
            + change
            + p.noise * dt_s.sqrt() * noise.gauss() * (self.speed_mps > 0.05) as u8 as f64)
            .max(0.0);

        if felt > p.threshold_n {
            let toward = self.felt_n.1.atan2(self.felt_n.0);
            let turn = wrap_angle(toward - self.heading_rad) * (dt_s / p.turn_time_s).min(1.0);
            self.heading_rad = wrap_angle(self.heading_rad + turn);
        }

        let walking = (self.speed_mps / 0.2).min(1.0);
        self.gait_phase =
            wrap_angle(self.gait_phase + std::f64::consts::TAU * p.cadence_hz * dt_s * walking);
        let forward = self.speed_mps * (1.0 + p.step_ripple * walking * self.gait_phase.sin());
        let sideways = p.sway_mps * walking * (0.5 * self.gait_phase).sin();
        let (s, c) = self.heading_rad.sin_cos();
        self.velocity_mps = (forward * c - sideways * s, forward * s + sideways * c);
        self.velocity_mps
    }

    /// Stops the person (walked into a wall).
    pub fn stop(&mut self) {
        self.speed_mps = 0.0;
        self.velocity_mps = (0.0, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_light_pull_gives_their_own_pace_and_a_hard_one_hurries_them() {
        let p = PersonParams::default();
        let pace = p.comfortable_speed_mps;
        assert_eq!(Person::steady_speed(&p, p.threshold_n), 0.0);
        let picked_up = Person::steady_speed(&p, p.threshold_n + p.pickup_n);
        assert!((picked_up - 0.95 * pace).abs() < 1e-3, "{picked_up}");
        // Anywhere between the pickup and the comfortable tension they keep their pace.
        for pull_n in [p.threshold_n + 2.0 * p.pickup_n, p.comfortable_tension_n] {
            let v = Person::steady_speed(&p, pull_n);
            assert!((v - pace).abs() < 0.01 * pace, "{pull_n} N: {v}");
        }
        let hurried = Person::steady_speed(&p, 3.0 * p.comfortable_tension_n);
        assert!(
            hurried > 1.1 * pace && hurried < p.max_speed_ratio * pace,
            "{hurried}"
        );
        let mut speeds = (0..400).map(|i| Person::steady_speed(&p, 0.05 * i as f64));
        let first = speeds.next().unwrap_or_default();
        speeds
            .try_fold(first, |last, v| (v >= last).then_some(v))
            .expect("monotonic in the pull");
    }
}
