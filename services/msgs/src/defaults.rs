//! Defaults that several services share: one place, so that the mapping service's inflated layer and
//! the planner's agree, and every planner steps at the same period.

/// Radius of the robot's footprint, m (0.30: a Go1-class quadruped's body half-length with margin).
pub const ROBOT_RADIUS_M: f64 = 0.30;
/// Radius of the person's footprint, m (0.25: shoulder half-width).
pub const PERSON_RADIUS_M: f64 = 0.25;
/// The planners' step T, s (the paper's 50 Hz control rate).
pub const PLANNING_STEP_S: f64 = 0.02;
/// The planners' horizon and the forecasts' length, steps (0.5 s at T; the paper gives no M_h).
pub const HORIZON_STEPS: usize = 25;
