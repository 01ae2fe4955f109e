//! The waypoint selector (paper III-D): from the person's position projected on the analytical path and
//! the HMP's forecast of their speed over the horizon, the next targets with
//! ‖x*_{k+1} − x*_k‖ = ‖ṽ_k‖ T along the path — faster people get wider spacing — never beyond the goal,
//! and, once the goal is within reach, ending there at rest (the remaining targets on the goal).
//!
//! Spacing is measured along the path (arc length), which equals the straight distance on straight
//! stretches and keeps targets on the path in turns.
//!
//! A person off the path is led back to it gradually (beyond the paper, which puts every target on the
//! path): with a return time τ > 0, target k keeps e^(−t_k/τ) of the person's signed distance from the
//! path, along the path's normal at that target. Targets all on the path would ask a person standing
//! 0.5 m beside it to be on it within the first step: the human motion planner then pulls hard sideways,
//! the person (who turns with a lag) overshoots, and the next correction pulls the other way.
//!
//! Turns and narrow passages slow the targets (beyond the paper, whose selector spaces them by the
//! forecast alone): [`SpeedLimits`] caps the speed along the path by its curvature (a lateral
//! acceleration) and its clearance, with the braking to reach each cap in time. A person carried into a
//! turn at their full pace overshoots it towards the outer wall, and one walking on at full pace into a
//! door the robot must thread slowly walks into the robot.

use crate::spline::Spline;

/// Coarse step of the projection search, m.
const PROJECTION_STEP_M: f64 = 0.1;
/// Golden-section iterations refining the projection (the bracket shrinks to 0.2 m · 0.618^n).
const PROJECTION_REFINE: usize = 24;

/// One target for the person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Position, map frame, m.
    pub x_m: f64,
    /// Position, m.
    pub y_m: f64,
    /// Arc length along the path, m.
    pub s_m: f64,
    /// Time from now at which the person should be there, s.
    pub t_s: f64,
}

/// The selector's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Targets x*_1 .. x*_M.
    pub targets: Vec<Target>,
    /// True when the last target is the goal.
    pub ends_at_goal: bool,
    /// Arc length from the person's projection to the goal, m.
    pub remaining_m: f64,
    /// Arc length of the person's projection, m.
    pub projection_s_m: f64,
    /// Distance from the person to the path, m.
    pub off_path_m: f64,
}

/// Bad selector input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectError {
    /// A forecast speed is negative or not finite.
    #[error("forecast speed {index} is {value} m/s; speeds must be finite and non-negative")]
    BadSpeed {
        /// Index in the forecast.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The person's position is not finite.
    #[error("person position ({0}, {1}) is not finite")]
    BadPosition(f64, f64),
    /// The forecast step is not positive.
    #[error("forecast step {0} s must be positive and finite")]
    BadStep(f64),
}

/// The arc length of the point of `path` nearest to `point`, searched within `window` = (from, to) of
/// arc length (the whole path when `None`).
pub fn project(path: &Spline, point: (f64, f64), window: Option<(f64, f64)>) -> (f64, f64) {
    let length = path.length();
    let (lo, hi) = window.map_or((0.0, length), |(a, b)| (a.max(0.0), b.min(length)));
    let dist = |s: f64| {
        let p = path.sample(s);
        (p.x - point.0).hypot(p.y - point.1)
    };
    let n = ((hi - lo) / PROJECTION_STEP_M).ceil().max(1.0) as usize;
    let (mut best_s, mut best_d) = (lo, f64::INFINITY);
    for k in 0..=n {
        let s = lo + (hi - lo) * k as f64 / n as f64;
        let d = dist(s);
        if d < best_d {
            (best_s, best_d) = (s, d);
        }
    }
    // Golden-section refinement in the bracket around the coarse minimum.
    let step = (hi - lo) / n as f64;
    let (mut a, mut b) = ((best_s - step).max(lo), (best_s + step).min(hi));
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (dist(c), dist(d));
    for _ in 0..PROJECTION_REFINE {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - r * (b - a);
            fc = dist(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + r * (b - a);
            fd = dist(d);
        }
    }
    let s = (a + b) / 2.0;
    let ds = dist(s);
    if ds < best_d {
        (s, ds)
    } else {
        (best_s, best_d)
    }
}

/// `v` when it is a positive number, else 0 (the selector's settings: 0 turns a behaviour off).
fn zero_unless_positive(v: f64) -> f64 {
    if v.is_finite() { v.max(0.0) } else { 0.0 }
}

/// How turns and narrow passages slow the targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slowing {
    /// Targets round a turn at this lateral acceleration at most, v ≤ √(a/|κ|), m/s²; 0: turns are not
    /// slowed.
    pub turn_lateral_accel_mps2: f64,
    /// Targets pass where the path's clearance is `narrow_clearance_m` or less at this speed at most,
    /// m/s; the cap rises without bound as the clearance nears `wide_clearance_m` (v ≤ v_n / (1 − w), w
    /// the clearance's share of the way from narrow to wide); 0: narrow passages are not slowed.
    pub narrow_speed_mps: f64,
    /// See `narrow_speed_mps`, m.
    pub narrow_clearance_m: f64,
    /// See `narrow_speed_mps`, m.
    pub wide_clearance_m: f64,
    /// The targets slow to each cap at this deceleration at most, m/s² (0: at once, where it begins).
    pub decel_mps2: f64,
    /// No cap is below this, m/s: the targets always lead a person at rest.
    pub floor_mps: f64,
}

/// Speed caps along a path, sampled every [`SpeedLimits::STEP_M`] of arc length: each the least of the
/// turn's and the passage's cap there and of the braking to every cap further on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpeedLimits {
    cap_mps: Vec<f64>,
}

impl SpeedLimits {
    /// Spacing of the caps along the path, m.
    pub const STEP_M: f64 = 0.1;

    /// No caps: the paper's selector.
    pub fn none() -> Self {
        Self::default()
    }

    /// The caps along `path` by `slowing`, `clearance_m` giving the clearance of a point from the
    /// map's obstacles (`None`: unknown, no passage cap there).
    pub fn along(
        path: &Spline,
        slowing: &Slowing,
        clearance_m: impl Fn(f64, f64) -> Option<f64>,
    ) -> Self {
        let a_turn = zero_unless_positive(slowing.turn_lateral_accel_mps2);
        let v_narrow = zero_unless_positive(slowing.narrow_speed_mps);
        if a_turn == 0.0 && v_narrow == 0.0 {
            return Self::none();
        }
        let (lo, hi) = (slowing.narrow_clearance_m, slowing.wide_clearance_m);
        let floor = zero_unless_positive(slowing.floor_mps);
        let n = (path.length() / Self::STEP_M).ceil() as usize + 1;
        let mut cap_mps: Vec<f64> = (0..n)
            .map(|i| {
                let p = path.sample((i as f64 * Self::STEP_M).min(path.length()));
                let turn = if a_turn > 0.0 && p.curvature.abs() > 1e-9 {
                    (a_turn / p.curvature.abs()).sqrt()
                } else {
                    f64::INFINITY
                };
                // The clearance is looked up only where a narrow passage can cap the speed.
                let clearance = if v_narrow > 0.0 {
                    clearance_m(p.x, p.y)
                } else {
                    None
                };
                let narrow = match clearance {
                    Some(c) if c < hi => {
                        let w = ((c - lo) / (hi - lo)).clamp(0.0, 1.0);
                        v_narrow / (1.0 - w)
                    }
                    _ => f64::INFINITY,
                };
                turn.min(narrow).max(floor)
            })
            .collect();
        // v² = v_next² + 2 a Δs: slow in time for every cap ahead.
        let a = zero_unless_positive(slowing.decel_mps2);
        if a > 0.0 {
            for i in (0..n.saturating_sub(1)).rev() {
                let reach = (cap_mps[i + 1].powi(2) + 2.0 * a * Self::STEP_M).sqrt();
                cap_mps[i] = cap_mps[i].min(reach);
            }
        }
        Self { cap_mps }
    }

    /// The cap at arc length `s_m`, m/s (infinite without caps); between samples, the lesser of the
    /// two around it.
    pub fn at(&self, s_m: f64) -> f64 {
        if self.cap_mps.is_empty() || !s_m.is_finite() {
            return f64::INFINITY;
        }
        let x = (s_m / Self::STEP_M).max(0.0);
        let last = self.cap_mps.len() - 1;
        let i = (x.floor() as usize).min(last);
        self.cap_mps[i].min(self.cap_mps[(i + 1).min(last)])
    }
}

/// The waypoint selector, keeping the last projection so that the person's progress is followed along the
/// path (a path passing near itself cannot make the projection jump).
#[derive(Debug, Clone)]
pub struct WaypointSelector {
    last_s_m: Option<f64>,
    /// Projection window around the last projection: this far back, m.
    back_m: f64,
    /// And this far ahead, m.
    ahead_m: f64,
    /// Beyond this distance from the path within the window, search the whole path, m.
    lost_m: f64,
    /// Return time τ to the path, s; 0 puts every target on the path (the paper's selector).
    return_time_s: f64,
    /// The targets slow to a stop on the goal at this deceleration at most, m/s²; 0 keeps the forecast
    /// speed to the goal (the paper's selector).
    goal_decel_mps2: f64,
    /// The current path's speed caps.
    limits: SpeedLimits,
}

impl Default for WaypointSelector {
    /// The paper's selector: every target on the path.
    fn default() -> Self {
        Self {
            last_s_m: None,
            back_m: 1.0,
            ahead_m: 3.0,
            lost_m: 1.0,
            return_time_s: 0.0,
            goal_decel_mps2: 0.0,
            limits: SpeedLimits::none(),
        }
    }
}

impl WaypointSelector {
    /// A selector leading a person off the path back to it with return time `return_time_s` (0: every
    /// target on the path; negative or not finite is taken as 0).
    pub fn with_return_time(return_time_s: f64) -> Self {
        Self {
            return_time_s: zero_unless_positive(return_time_s),
            ..Self::default()
        }
    }

    /// This selector with targets that slow to a stop on the goal at `decel_mps2` at most: a person
    /// answers a drop in the pull only after their reaction delay and tension memory, so targets that
    /// keep the forecast speed to the goal and stop there dead are met by an overshoot (0, negative or
    /// not finite: no slowing).
    pub fn braking_to_goal(self, decel_mps2: f64) -> Self {
        Self {
            goal_decel_mps2: zero_unless_positive(decel_mps2),
            ..self
        }
    }

    /// Forgets the last projection and takes the speed caps of a new path.
    pub fn new_path(&mut self, limits: SpeedLimits) {
        self.last_s_m = None;
        self.limits = limits;
    }

    /// The next targets for the person at `person_m` with forecast speeds ‖ṽ_1‖ .. ‖ṽ_M‖ (m/s), one
    /// per step of `step_s`.
    pub fn select(
        &mut self,
        path: &Spline,
        person_m: (f64, f64),
        speeds_mps: &[f64],
        step_s: f64,
    ) -> Result<Selection, SelectError> {
        if !(person_m.0.is_finite() && person_m.1.is_finite()) {
            return Err(SelectError::BadPosition(person_m.0, person_m.1));
        }
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(SelectError::BadStep(step_s));
        }
        if let Some((index, &value)) = speeds_mps
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(SelectError::BadSpeed { index, value });
        }
        let mut found = None;
        if let Some(last) = self.last_s_m {
            let near = project(
                path,
                person_m,
                Some((last - self.back_m, last + self.ahead_m)),
            );
            if near.1 <= self.lost_m {
                found = Some(near);
            }
        }
        let (s0, off_path_m) = found.unwrap_or_else(|| project(path, person_m, None));
        self.last_s_m = Some(s0);
        let length = path.length();
        // The person's signed distance from the path, left of its direction positive.
        let at = path.sample(s0);
        let lateral_m =
            (person_m.1 - at.y) * at.heading_rad.cos() - (person_m.0 - at.x) * at.heading_rad.sin();
        let mut s = s0;
        let targets = speeds_mps
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                let v = v.min(self.limits.at(s));
                let a = self.goal_decel_mps2;
                // v² = 2 a d to stop on the goal, plus a T so that the last steps still arrive.
                let v = if a > 0.0 {
                    v.min((2.0 * a * (length - s)).sqrt() + a * step_s)
                } else {
                    v
                };
                s = (s + v * step_s).min(length);
                let t_s = (k + 1) as f64 * step_s;
                let p = path.sample(s);
                let kept_m = if self.return_time_s > 0.0 {
                    lateral_m * (-t_s / self.return_time_s).exp()
                } else {
                    0.0
                };
                Target {
                    x_m: p.x - kept_m * p.heading_rad.sin(),
                    y_m: p.y + kept_m * p.heading_rad.cos(),
                    s_m: s,
                    t_s,
                }
            })
            .collect::<Vec<_>>();
        Ok(Selection {
            ends_at_goal: targets.last().is_some_and(|t| t.s_m >= length),
            targets,
            remaining_m: length - s0,
            projection_s_m: s0,
            off_path_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(length: f64) -> Spline {
        Spline::through(&[(0.0, 0.0), (length, 0.0)]).unwrap()
    }

    #[test]
    fn spacing_follows_the_forecast_speed() {
        let path = line(20.0);
        let mut sel = WaypointSelector::default();
        let slow = sel.select(&path, (2.0, 0.3), &[0.5; 10], 0.1).unwrap();
        let fast = sel.select(&path, (2.0, 0.3), &[1.2; 10], 0.1).unwrap();
        assert!((slow.projection_s_m - 2.0).abs() < 1e-6);
        assert!((slow.off_path_m - 0.3).abs() < 1e-6);
        for (sel, v) in [(&slow, 0.5), (&fast, 1.2)] {
            let mut prev = (2.0, 0.0);
            for t in &sel.targets {
                let d = (t.x_m - prev.0).hypot(t.y_m - prev.1);
                assert!((d - v * 0.1).abs() < 1e-6, "{d}");
                prev = (t.x_m, t.y_m);
            }
            assert!(!sel.ends_at_goal);
        }
        // A varying forecast: each spacing is that step's speed times T.
        let varying = [0.2, 0.4, 0.8, 1.0];
        let got = sel.select(&path, (2.0, 0.0), &varying, 0.5).unwrap();
        let s: Vec<f64> = got.targets.iter().map(|t| t.s_m).collect();
        assert!(
            (s[0] - 2.1).abs() < 1e-6 && (s[3] - (2.0 + 0.5 * 2.4)).abs() < 1e-6,
            "{s:?}"
        );
        assert!((got.targets[2].t_s - 1.5).abs() < 1e-12);
    }

    #[test]
    fn a_person_off_the_path_is_led_back_to_it_with_the_return_time() {
        let path = line(20.0);
        let mut sel = WaypointSelector::with_return_time(1.0);
        // 0.5 m left of the path: each target keeps e^(−t/τ) of that, ahead along the path.
        let got = sel.select(&path, (2.0, 0.5), &[1.0; 20], 0.1).unwrap();
        for t in &got.targets {
            assert!((t.y_m - 0.5 * (-t.t_s).exp()).abs() < 1e-9, "{t:?}");
            assert!((t.x_m - (2.0 + t.t_s)).abs() < 1e-9, "{t:?}");
        }
        // Right of the path, on a path heading north: the offset is kept along its normal.
        let north = Spline::through(&[(0.0, 0.0), (0.0, 20.0)]).unwrap();
        let got = sel.select(&north, (0.4, 3.0), &[1.0; 5], 0.1).unwrap();
        let first = got.targets[0];
        assert!(
            (first.x_m - 0.4 * (-0.1f64).exp()).abs() < 1e-9,
            "{first:?}"
        );
        assert!((first.y_m - 3.1).abs() < 1e-9, "{first:?}");
        // A person on the path, or the paper's selector: every target on the path.
        let on = sel.select(&path, (2.0, 0.0), &[1.0; 5], 0.1).unwrap();
        assert!(on.targets.iter().all(|t| t.y_m.abs() < 1e-12));
        let mut paper = WaypointSelector::default();
        let got = paper.select(&path, (2.0, 0.5), &[1.0; 5], 0.1).unwrap();
        assert!(got.targets.iter().all(|t| t.y_m.abs() < 1e-12));
        assert_eq!(
            WaypointSelector::with_return_time(f64::NAN).return_time_s,
            0.0
        );
    }

    #[test]
    fn braking_targets_slow_to_a_stop_on_the_goal() {
        let path = line(5.0);
        let mut sel = WaypointSelector::default().braking_to_goal(0.5);
        // 1 m/s forecast, 2 m before the goal: the braking distance at 0.5 m/s² is 1 m.
        let got = sel.select(&path, (3.0, 0.0), &[1.0; 200], 0.02).unwrap();
        let mut prev = 3.0;
        for t in &got.targets {
            let v = (t.s_m - prev) / 0.02;
            let cap = (2.0 * 0.5 * (5.0 - prev)).sqrt() + 0.5 * 0.02;
            assert!(v <= 1.0 + 1e-9 && v <= cap + 1e-9, "{t:?}: {v} m/s");
            prev = t.s_m;
        }
        // The forecast speed until the braking distance, slower after it, and on the goal in the end.
        let at = |t_s: f64| got.targets[(t_s / 0.02) as usize - 1].s_m;
        assert!((at(0.5) - 3.5).abs() < 1e-9, "{}", at(0.5));
        assert!(at(1.5) < 4.5 && at(1.5) > 4.0, "{}", at(1.5));
        assert!(got.ends_at_goal, "{:?}", got.targets.last());
        // Without braking, the forecast speed to the goal.
        let mut paper = WaypointSelector::default();
        let got = paper.select(&path, (3.0, 0.0), &[1.0; 200], 0.02).unwrap();
        assert!((got.targets[74].s_m - 4.5).abs() < 1e-9);
        assert_eq!(
            WaypointSelector::default()
                .braking_to_goal(f64::NAN)
                .goal_decel_mps2,
            0.0
        );
    }

    #[test]
    fn never_beyond_the_goal_and_ends_at_rest() {
        let path = line(5.0);
        let mut sel = WaypointSelector::default();
        let got = sel.select(&path, (4.5, 0.0), &[1.0; 20], 0.1).unwrap();
        assert!(got.ends_at_goal);
        assert!((got.remaining_m - 0.5).abs() < 1e-6);
        let last = got.targets.last().unwrap();
        assert!((last.x_m - 5.0).abs() < 1e-9);
        // At rest: the last targets coincide on the goal.
        let tail = &got.targets[got.targets.len() - 5..];
        assert!(tail.iter().all(|t| (t.s_m - 5.0).abs() < 1e-12));
    }

    #[test]
    fn projection_follows_progress_on_a_path_passing_near_itself() {
        // A hairpin: out along y = 0, back along y = 0.6.
        let path =
            Spline::through(&[(0.0, 0.0), (5.0, 0.0), (5.3, 0.3), (5.0, 0.6), (0.0, 0.6)]).unwrap();
        let mut sel = WaypointSelector::default();
        let a = sel.select(&path, (1.0, 0.25), &[1.0], 0.1).unwrap();
        assert!(a.projection_s_m < 2.0, "{}", a.projection_s_m);
        let b = sel.select(&path, (2.0, 0.32), &[1.0], 0.1).unwrap();
        // Nearer the return leg, but the person is still walking out.
        assert!(b.projection_s_m < 3.0, "{}", b.projection_s_m);
        // Far off the window: a global search finds the return leg.
        sel.new_path(SpeedLimits::none());
        let c = sel.select(&path, (1.0, 0.65), &[1.0], 0.1).unwrap();
        assert!(c.projection_s_m > path.length() - 2.0);
    }

    fn slowing(turn: f64, narrow: f64, decel: f64) -> Slowing {
        Slowing {
            turn_lateral_accel_mps2: turn,
            narrow_speed_mps: narrow,
            narrow_clearance_m: 0.3,
            wide_clearance_m: 0.6,
            decel_mps2: decel,
            floor_mps: 0.2,
        }
    }

    #[test]
    fn turns_cap_the_speed_by_the_lateral_acceleration_and_are_braked_for() {
        // 10 m straight, a quarter circle of radius 2 m, 10 m straight.
        let r = 2.0;
        let mut pts: Vec<(f64, f64)> = (0..10).map(|k| (k as f64, 0.0)).collect();
        pts.extend((0..=12).map(|k| {
            let a = std::f64::consts::FRAC_PI_2 * k as f64 / 12.0;
            (10.0 + r * a.sin(), r - r * a.cos())
        }));
        pts.extend((1..=10).map(|k| (12.0, 2.0 + k as f64)));
        let path = Spline::through(&pts).unwrap();
        let limits = SpeedLimits::along(&path, &slowing(0.5, 0.0, 0.4), |_, _| None);
        let mid_turn = 10.0 + std::f64::consts::FRAC_PI_4 * r;
        let v_turn = (0.5 * r).sqrt();
        assert!(
            (limits.at(mid_turn) - v_turn).abs() < 0.05,
            "{}",
            limits.at(mid_turn)
        );
        // Before the turn, no faster than braking at 0.4 m/s² allows; far before and far after, no cap.
        for d in [0.5, 1.0, 2.0] {
            let cap = limits.at(10.0 - d);
            assert!(
                cap <= (v_turn.powi(2) + 2.0 * 0.4 * (d + 0.1)).sqrt() + 0.05,
                "{d}: {cap}"
            );
            assert!(cap > v_turn, "{d}: {cap}");
        }
        assert!(limits.at(1.0) > 2.0 && limits.at(path.length() - 1.0) > 2.0);
        // The selector's targets keep to the cap: spacing at most the cap times T.
        let mut sel = WaypointSelector::default();
        sel.new_path(limits.clone());
        let got = sel
            .select(&path, (mid_turn - 0.5, 0.0), &[1.2; 20], 0.1)
            .unwrap();
        let mut prev = got.projection_s_m;
        for t in &got.targets {
            let v = (t.s_m - prev) / 0.1;
            assert!(v <= limits.at(prev) + 1e-9 && v < 1.2, "{t:?}: {v} m/s");
            prev = t.s_m;
        }
        // Turns off: no caps at all.
        let off = SpeedLimits::along(&path, &slowing(0.0, 0.0, 0.4), |_, _| Some(0.1));
        assert_eq!(off, SpeedLimits::none());
        assert!(off.at(mid_turn).is_infinite());
    }

    #[test]
    fn narrow_passages_cap_the_speed_by_the_clearance() {
        // A straight 20 m path through a door 0.6 m wide between 9.8 and 10.2 m; 1.6 m wide elsewhere.
        let path = line(20.0);
        let clearance = |x: f64, _y: f64| Some(if (9.8..=10.2).contains(&x) { 0.3 } else { 0.8 });
        let limits = SpeedLimits::along(&path, &slowing(0.0, 0.5, 0.4), clearance);
        assert!((limits.at(10.0) - 0.5).abs() < 1e-9, "{}", limits.at(10.0));
        // Braked for: at 1 m before the door v² ≤ 0.5² + 2 · 0.4 · 1.
        let before = limits.at(8.8);
        assert!(
            before <= (0.25 + 0.8f64 * 1.0).sqrt() + 1e-9 && before > 0.5,
            "{before}"
        );
        assert!(limits.at(2.0) > 2.0 && limits.at(15.0).is_infinite());
        // Between narrow and wide, in between: half way, twice the narrow speed.
        let half = SpeedLimits::along(&path, &slowing(0.0, 0.5, 0.0), |_, _| Some(0.45));
        assert!((half.at(5.0) - 1.0).abs() < 1e-9, "{}", half.at(5.0));
        // The floor holds however narrow.
        let tight = SpeedLimits::along(&path, &slowing(0.0, 0.05, 0.0), |_, _| Some(0.0));
        assert!((tight.at(5.0) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_refused() {
        let path = line(5.0);
        let mut sel = WaypointSelector::default();
        let e = sel
            .select(&path, (1.0, 0.0), &[0.5, f64::NAN], 0.1)
            .unwrap_err();
        assert!(matches!(e, SelectError::BadSpeed { index: 1, .. }), "{e}");
        assert!(matches!(
            sel.select(&path, (1.0, 0.0), &[-0.1], 0.1),
            Err(SelectError::BadSpeed { index: 0, .. })
        ));
        assert!(matches!(
            sel.select(&path, (f64::INFINITY, 0.0), &[0.5], 0.1),
            Err(SelectError::BadPosition(..))
        ));
        assert!(matches!(
            sel.select(&path, (1.0, 0.0), &[0.5], 0.0),
            Err(SelectError::BadStep(..))
        ));
    }
}
