//! Seeded populations of simulated people: the training "volunteers" and a separate held-out group.
//!
//! Each parameter is drawn uniformly from the range documented on [`PersonParams`]; comfortable speeds
//! span 0.4-1.4 m/s so slow, medium and fast walkers are all present.

use crate::noise::Noise;
use crate::params::PersonParams;

/// Seed of the training volunteers.
pub const VOLUNTEER_SEED: u64 = 2024;
/// Seed of the held-out people (never used for training).
pub const HELD_OUT_SEED: u64 = 7_777_777;
/// Number of people in each fixed population.
pub const POPULATION_SIZE: usize = 10;

/// `n` people drawn from `seed`, named `<prefix>01`, `<prefix>02`, ...
pub fn draw(seed: u64, n: usize, prefix: &str) -> Vec<PersonParams> {
    let mut r = Noise::new(seed);
    (0..n)
        .map(|i| {
            // Spread speeds evenly over the range (stratified), then jitter, so every population has
            // slow and fast walkers even when small.
            let slot = (i as f64 + r.uniform(0.0, 1.0)) / n as f64;
            let threshold_n = r.uniform(1.0, 3.0);
            PersonParams {
                id: format!("{prefix}{:02}", i + 1),
                comfortable_speed_mps: 0.4 + 1.0 * slot,
                threshold_n,
                comfortable_tension_n: threshold_n + r.uniform(3.0, 7.0),
                max_speed_ratio: r.uniform(1.2, 1.5),
                reaction_delay_s: r.uniform(0.1, 0.5),
                tension_memory_s: r.uniform(0.2, 0.8),
                speed_lag_s: r.uniform(0.3, 0.8),
                accel_mps2: r.uniform(0.5, 1.2),
                decel_mps2: r.uniform(0.8, 1.5),
                turn_time_s: r.uniform(0.3, 1.0),
                fatigue_fraction: r.uniform(0.02, 0.10),
                fatigue_time_s: r.uniform(600.0, 1800.0),
                cadence_hz: r.uniform(1.6, 2.0),
                step_ripple: r.uniform(0.04, 0.10),
                sway_mps: r.uniform(0.02, 0.06),
                noise: r.uniform(0.05, 0.15),
                radius_m: 0.25,
                // Drawn last so that adding it left every other parameter of each person as it was.
                pickup_n: r.uniform(0.5, 2.0),
            }
        })
        .collect()
}

/// The fixed training volunteers (`v01`..`v10`).
pub fn volunteers() -> Vec<PersonParams> {
    draw(VOLUNTEER_SEED, POPULATION_SIZE, "v")
}

/// The fixed held-out people for evaluation (`h01`..`h10`).
pub fn held_out() -> Vec<PersonParams> {
    draw(HELD_OUT_SEED, POPULATION_SIZE, "h")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn populations_are_fixed_valid_and_spread() {
        let v = volunteers();
        assert_eq!(v, volunteers(), "seeded");
        assert_eq!(v.len(), 10);
        let h = held_out();
        assert_ne!(v[0], h[0]);
        for p in v.iter().chain(&h) {
            p.validate().unwrap();
            assert!(!p.describe().is_empty());
        }
        let speeds: Vec<f64> = v.iter().map(|p| p.comfortable_speed_mps).collect();
        assert!(
            speeds.iter().any(|&s| s < 0.6) && speeds.iter().any(|&s| s > 1.2),
            "{speeds:?}"
        );
    }
}
