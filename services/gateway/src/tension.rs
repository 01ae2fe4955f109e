//! The leash motor's tension loop: PI on the force sensor with feed-forward of the target, current
//! limits, and anti-windup by conditional integration (the integrator only moves when that does not push
//! further into saturation), so a saturated motor does not overshoot once the demand drops.

/// Gains and limits of the tension loop. Defaults: tuned on the simulated motor (5 N/A, 5 A, 30 Hz,
/// 1 N friction) at 500 Hz, where a 2 -> 12 N step rises (10-90 %) in 8 ms with 3.4 % overshoot
/// (`cargo test -p bvip-gateway --test tension_step -- --nocapture`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TensionGains {
    /// Proportional gain, A per N of error.
    pub kp_a_per_n: f64,
    /// Integral gain, A per N·s of error.
    pub ki_a_per_ns: f64,
    /// Feed-forward: motor current per N of target (the inverse of the motor's N per A).
    pub feedforward_a_per_n: f64,
    /// Most current the driver may command, A (≥ 0).
    pub max_current_a: f64,
    /// Least current, A: the motor only pulls (negative values let it pay out actively).
    pub min_current_a: f64,
}

impl Default for TensionGains {
    fn default() -> Self {
        Self {
            kp_a_per_n: 0.05,
            ki_a_per_ns: 2.0,
            feedforward_a_per_n: 0.2,
            max_current_a: 5.0,
            min_current_a: 0.0,
        }
    }
}

impl TensionGains {
    /// Refuses gains the loop cannot run with, naming the key under `table` (`gateway.tension`).
    pub fn validate(&self, table: &str) -> Result<(), bvip_types::InvalidSetting> {
        use bvip_types::InvalidSetting;
        for (name, v) in [
            ("kp_a_per_n", self.kp_a_per_n),
            ("ki_a_per_ns", self.ki_a_per_ns),
            ("feedforward_a_per_n", self.feedforward_a_per_n),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(InvalidSetting::new(
                    format!("{table}.{name}"),
                    v,
                    "must be zero or positive",
                ));
            }
        }
        if !(self.max_current_a.is_finite() && self.max_current_a > 0.0) {
            return Err(InvalidSetting::new(
                format!("{table}.max_current_a"),
                self.max_current_a,
                "must be a positive number of amperes",
            ));
        }
        if !(self.min_current_a.is_finite() && self.min_current_a < self.max_current_a) {
            return Err(InvalidSetting::new(
                format!("{table}.min_current_a"),
                self.min_current_a,
                format!("must be below max_current_a ({} A)", self.max_current_a),
            ));
        }
        Ok(())
    }
}

/// The loop's state.
#[derive(Debug, Clone)]
pub struct TensionLoop {
    gains: TensionGains,
    integral_a: f64,
}

impl TensionLoop {
    /// A loop at rest.
    pub fn new(gains: TensionGains) -> Self {
        Self {
            gains,
            integral_a: 0.0,
        }
    }

    /// The current to command for `target_n` with the force sensor reading `measured_n`, after `dt_s`.
    /// Non-finite inputs command the feed-forward of zero and leave the integrator untouched.
    pub fn step(&mut self, target_n: f64, measured_n: f64, dt_s: f64) -> f64 {
        let g = self.gains;
        if !(target_n.is_finite() && measured_n.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return g.min_current_a.max(0.0).min(g.max_current_a);
        }
        let error = target_n - measured_n;
        let unsaturated = g.feedforward_a_per_n * target_n + g.kp_a_per_n * error + self.integral_a;
        let pushing_up = unsaturated >= g.max_current_a && error > 0.0;
        let pushing_down = unsaturated <= g.min_current_a && error < 0.0;
        if !(pushing_up || pushing_down) {
            self.integral_a += g.ki_a_per_ns * error * dt_s;
        }
        (g.feedforward_a_per_n * target_n + g.kp_a_per_n * error + self.integral_a)
            .clamp(g.min_current_a, g.max_current_a)
    }

    /// Forgets the integrator (after a fault or when the motor is disabled).
    pub fn reset(&mut self) {
        self.integral_a = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A motor whose tension follows current x N/A with a 20 ms lag, minus 1.5 N of friction.
    struct Plant {
        tension_n: f64,
    }

    impl Plant {
        fn step(&mut self, current_a: f64, dt: f64) -> f64 {
            let target = (current_a * 5.0 - 1.5).max(0.0);
            self.tension_n += (target - self.tension_n) * (dt / 0.02).min(1.0);
            self.tension_n
        }
    }

    const GAINS: TensionGains = TensionGains {
        kp_a_per_n: 0.05,
        ki_a_per_ns: 4.0,
        feedforward_a_per_n: 0.2,
        max_current_a: 5.0,
        min_current_a: 0.0,
    };

    #[test]
    fn tracks_a_step_without_steady_state_error_despite_friction() {
        let (mut pi, mut plant) = (TensionLoop::new(GAINS), Plant { tension_n: 0.0 });
        let dt = 0.002;
        let mut peak: f64 = 0.0;
        let mut measured = 0.0;
        for _ in 0..1000 {
            let i = pi.step(10.0, measured, dt);
            measured = plant.step(i, dt);
            peak = peak.max(measured);
        }
        assert!((measured - 10.0).abs() < 0.05, "{measured}");
        assert!(peak < 10.0 * 1.1, "overshoot {peak}");
    }

    #[test]
    fn saturation_does_not_wind_up() {
        let (mut pi, mut plant) = (TensionLoop::new(GAINS), Plant { tension_n: 0.0 });
        let dt = 0.002;
        let mut measured = 0.0;
        // Ask for more than the motor can give for a second, then for 8 N.
        for _ in 0..500 {
            let i = pi.step(40.0, measured, dt);
            assert!(i <= 5.0);
            measured = plant.step(i, dt);
        }
        // A wound-up integrator (4 A/Ns x 16.5 N x 1 s = 66 A) would hold the motor at its limit for
        // seconds; with conditional integration the tension is within 0.5 N of 8 N in under 0.2 s.
        let mut settled_at = None;
        for k in 0..1000 {
            let i = pi.step(8.0, measured, dt);
            measured = plant.step(i, dt);
            if (measured - 8.0).abs() < 0.5 {
                settled_at.get_or_insert(k);
            } else {
                settled_at = None;
            }
        }
        let settled_at = settled_at.expect("settles");
        assert!(settled_at < 100, "settled after {settled_at} steps");
        assert!((measured - 8.0).abs() < 0.05, "{measured}");
    }

    #[test]
    fn gains_the_loop_cannot_run_with_are_refused_by_name() {
        assert_eq!(TensionGains::default().validate("gateway.tension"), Ok(()));
        let g = TensionGains {
            ki_a_per_ns: f64::NAN,
            ..TensionGains::default()
        };
        assert_eq!(
            g.validate("gateway.tension").unwrap_err().key,
            "gateway.tension.ki_a_per_ns"
        );
        let g = TensionGains {
            min_current_a: 6.0,
            ..TensionGains::default()
        };
        assert_eq!(
            g.validate("gateway.tension").unwrap_err().key,
            "gateway.tension.min_current_a"
        );
    }

    #[test]
    fn bad_inputs_command_no_pull() {
        let mut pi = TensionLoop::new(GAINS);
        assert_eq!(pi.step(f64::NAN, 0.0, 0.002), 0.0);
        assert_eq!(pi.step(5.0, f64::INFINITY, 0.002), 0.0);
        assert_eq!(pi.step(5.0, 0.0, 0.0), 0.0);
    }
}
