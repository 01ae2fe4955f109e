//! The planner service's state machine, with no bus: map, goal, person and forecast in; path, waypoints
//! and plan replies out. `main.rs` feeds it from Zenoh and publishes what it returns.

use std::time::Instant;

use bvip_grid::Grid;
use bvip_msgs as msgs;

use crate::Config;
use crate::guide::{Action, GuideWatch, PairNow, Recovery};
use crate::plan::{GlobalPlanner, Plan, PlanError};
use crate::waypoints::{SelectError, Selection, Slowing, SpeedLimits, WaypointSelector, project};

/// What the core could not do, with the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoreError {
    /// The map message is inconsistent.
    #[error("map message refused: {0}")]
    BadMap(String),
    /// No map yet.
    #[error("no map yet: the planner waits for the mapping service's map")]
    NoMap,
    /// A message field is missing or not finite.
    #[error("{0}")]
    BadInput(String),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// Waypoint selection failed.
    #[error(transparent)]
    Select(#[from] SelectError),
}

/// The contract's `Path` for a plan, sampled every `step_m`.
pub fn path_message(plan: &Plan, step_m: f64, goal_id: &str) -> msgs::Path {
    msgs::Path {
        header: None,
        samples: plan
            .samples(step_m)
            .into_iter()
            .map(|p| msgs::PathSample {
                position: Some(msgs::Vec2 { x: p.x, y: p.y }),
                s_m: p.s,
                heading_rad: p.heading_rad,
                curvature_per_m: p.curvature,
            })
            .collect(),
        length_m: plan.length_m(),
        goal_id: goal_id.to_owned(),
    }
}

/// The person's latest state.
#[derive(Debug, Clone, Copy)]
struct Person {
    position_m: (f64, f64),
    speed_mps: f64,
}

/// A person taken to have arrived who is this much beyond the goal's tolerance is guided again, m.
const DEPART_MARGIN_M: f64 = 0.5;

/// The latest HMP forecast and when it arrived.
#[derive(Debug, Clone)]
struct Forecast {
    speeds_mps: Vec<f64>,
    step_s: f64,
    /// Arrival on the caller's clock, s.
    received_s: f64,
}

/// A failed replan from the person is tried again after this, s: the previous path is kept meanwhile
/// (a person pressed against a wall may stand where no path starts), and a search that keeps failing
/// does not run every period.
pub const REPLAN_RETRY_S: f64 = 1.0;

/// The robot is looked for on the path this far either side of the person's projection, m: the leash
/// is at most a few metres long.
const ROBOT_SEARCH_M: f64 = 5.0;

/// Spacing of the clearance samples along the way ahead that narrow the lead, m.
const NARROW_SAMPLE_M: f64 = 0.1;

/// The planner service's state.
pub struct PlannerCore {
    config: Config,
    map: Option<Grid>,
    planner: Option<GlobalPlanner>,
    goal: Option<msgs::Goal>,
    plan: Option<Plan>,
    path_changed: bool,
    selector: WaypointSelector,
    person: Option<Person>,
    forecast: Option<Forecast>,
    /// The last failed replan from the person, s (none once one succeeds).
    replan_failed_at_s: Option<f64>,
    /// The first failure of a run of them, for the shell to report once.
    replan_error: Option<CoreError>,
    /// The watch over the pair's progress towards the current goal.
    watch: GuideWatch,
    /// The localized robot's position, m.
    robot_m: Option<(f64, f64)>,
    /// The measured leash tension, N.
    tension_n: Option<f64>,
    /// When the robot's leash reading last arrived, s (the planner's clock): the robot is in reach.
    robot_heard_s: Option<f64>,
    /// When the robot was heard again after an outage (none before the first outage), s.
    robot_back_s: Option<f64>,
}

fn finite_xy(v: Option<msgs::Vec2>, what: &str) -> Result<(f64, f64), CoreError> {
    match v {
        Some(p) if p.x.is_finite() && p.y.is_finite() => Ok((p.x, p.y)),
        Some(p) => Err(CoreError::BadInput(format!(
            "{what} ({}, {}) is not finite",
            p.x, p.y
        ))),
        None => Err(CoreError::BadInput(format!("{what} is missing"))),
    }
}

impl PlannerCore {
    /// A core with no map yet.
    pub fn new(config: Config) -> Self {
        let selector = WaypointSelector::with_return_time(config.return_to_path_s)
            .braking_to_goal(config.goal_decel_mps2);
        let watch = GuideWatch::new(config.guide);
        Self {
            config,
            map: None,
            planner: None,
            goal: None,
            plan: None,
            path_changed: false,
            selector,
            person: None,
            forecast: None,
            replan_failed_at_s: None,
            replan_error: None,
            watch,
            robot_m: None,
            tension_n: None,
            robot_heard_s: None,
            robot_back_s: None,
        }
    }

    /// A new map: inflates it and replans towards the current goal, if any.
    pub fn on_map(&mut self, msg: &msgs::OccupancyGrid) -> Result<(), CoreError> {
        let grid =
            bvip_grid::message::from_message(msg).map_err(|e| CoreError::BadMap(e.to_string()))?;
        self.set_map(&grid);
        self.replan()
    }

    /// Uses `grid` as the map (no replan).
    pub fn set_map(&mut self, grid: &Grid) {
        self.planner = Some(GlobalPlanner::new(grid, &self.config.plan_params()));
        self.map = Some(grid.clone());
    }

    /// A new goal: plans from the person's position (the plan waits for one if none came yet).
    pub fn on_goal(&mut self, goal: &msgs::Goal) -> Result<(), CoreError> {
        finite_xy(goal.position, "goal position")?;
        self.goal = Some(goal.clone());
        self.watch = GuideWatch::new(self.config.guide);
        self.replan()
    }

    /// The localized robot (`state/robot`): where it is along the path tells whether it still leads.
    pub fn on_robot(&mut self, state: &msgs::RobotState) -> Result<(), CoreError> {
        match state.pose {
            Some(p) if p.x.is_finite() && p.y.is_finite() => {
                self.robot_m = Some((p.x, p.y));
                Ok(())
            }
            Some(p) => Err(CoreError::BadInput(format!(
                "robot position ({}, {}) is not finite",
                p.x, p.y
            ))),
            None => Err(CoreError::BadInput("robot pose is missing".into())),
        }
    }

    /// The leash (`state/leash`) at `now_s`: a strong pull on a person who does not move is a blocked
    /// pull, and a robot that sends no reading for `guide.robot_silent_s` is out of reach.
    pub fn on_leash(&mut self, state: &msgs::LeashState, now_s: f64) -> Result<(), CoreError> {
        if !state.tension_n.is_finite() {
            return Err(CoreError::BadInput(format!(
                "leash tension {} N is not finite",
                state.tension_n
            )));
        }
        self.tension_n = Some(state.tension_n);
        if self
            .robot_heard_s
            .is_some_and(|t| now_s - t > self.config.guide.robot_silent_s)
        {
            self.robot_back_s = Some(now_s);
        }
        self.robot_heard_s = Some(now_s);
        Ok(())
    }

    /// Whether the robot is in reach at `now_s`: not silent for `guide.robot_silent_s` since its last
    /// leash reading, and, after an outage, heard again for `guide.rejoin_s`. Before the first reading
    /// it counts as in reach: the person, located from the leash, is what gates the guide then.
    pub fn robot_in_reach(&self, now_s: f64) -> bool {
        let g = &self.config.guide;
        self.robot_heard_s
            .is_none_or(|t| now_s - t <= g.robot_silent_s)
            && self.robot_back_s.is_none_or(|t| now_s - t >= g.rejoin_s)
    }

    /// The person's latest state (position and velocity from the mapping service).
    pub fn on_person(&mut self, state: &msgs::HumanState) -> Result<(), CoreError> {
        let position_m = finite_xy(state.position, "person position")?;
        let v = state.velocity.unwrap_or_default();
        let speed_mps = if v.x.is_finite() && v.y.is_finite() {
            v.x.hypot(v.y)
        } else {
            0.0
        };
        let first = self.person.is_none();
        self.person = Some(Person {
            position_m,
            speed_mps,
        });
        if first && self.plan.is_none() && self.goal.is_some() {
            self.replan()?;
        }
        Ok(())
    }

    /// The HMP's forecast of the person's velocity, arrived at `now_s` on the caller's clock (the
    /// same clock [`Self::waypoints`] is given: a simulation passes its own time, so a run repeats).
    pub fn on_forecast(
        &mut self,
        forecast: &msgs::HumanForecast,
        now_s: f64,
    ) -> Result<(), CoreError> {
        let speeds_mps: Vec<f64> = forecast.velocities.iter().map(|v| v.x.hypot(v.y)).collect();
        if let Some(i) = speeds_mps.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::BadInput(format!(
                "forecast velocity {i} is not finite"
            )));
        }
        if !(forecast.step_s.is_finite() && forecast.step_s > 0.0) {
            return Err(CoreError::BadInput(format!(
                "forecast step {} s is not positive",
                forecast.step_s
            )));
        }
        self.forecast = Some(Forecast {
            speeds_mps,
            step_s: forecast.step_s,
            received_s: now_s,
        });
        Ok(())
    }

    /// A plan from the person's position to the goal, when both and a map are known.
    fn plan_from_person(&mut self) -> Result<Option<Plan>, CoreError> {
        let (Some(goal), Some(person)) = (&self.goal, self.person) else {
            return Ok(None);
        };
        let planner = self.planner.as_mut().ok_or(CoreError::NoMap)?;
        let to = finite_xy(goal.position, "goal position")?;
        Ok(Some(planner.plan(person.position_m, to)?))
    }

    fn use_plan(&mut self, plan: Plan) {
        let c = &self.config;
        let slowing = Slowing {
            turn_lateral_accel_mps2: c.turn_lateral_accel_mps2,
            narrow_speed_mps: c.narrow_speed_mps,
            narrow_clearance_m: c.narrow_clearance_m,
            wide_clearance_m: c.wide_clearance_m,
            decel_mps2: c.slowing_decel_mps2,
            floor_mps: c.min_speed_mps,
        };
        let limits = match &self.planner {
            Some(planner) => {
                SpeedLimits::along(&plan.spline, &slowing, |x, y| planner.clearance_at(x, y))
            }
            None => SpeedLimits::none(),
        };
        self.selector.new_path(limits);
        self.plan = Some(plan);
        self.path_changed = true;
    }

    /// Replans from the person's position to the goal, when both and a map are known; a search that
    /// fails drops the plan (a new goal or map makes the old one wrong).
    fn replan(&mut self) -> Result<(), CoreError> {
        match self.plan_from_person() {
            Ok(Some(plan)) => {
                self.use_plan(plan);
                Ok(())
            }
            Ok(None) => Ok(()),
            Err(e) => {
                if matches!(e, CoreError::Plan(_)) {
                    self.plan = None;
                }
                Err(e)
            }
        }
    }

    /// Replans from the person at `now_s` for a person off the path: true with a new plan. On failure the
    /// previous plan is kept (the selector leads the person back to it) and the attempt is not repeated
    /// for [`REPLAN_RETRY_S`]; the first failure of a run is kept for [`Self::take_replan_error`].
    fn replan_from_person(&mut self, now_s: f64) -> bool {
        if self
            .replan_failed_at_s
            .is_some_and(|t| now_s - t < REPLAN_RETRY_S)
        {
            return false;
        }
        match self.plan_from_person() {
            Ok(Some(plan)) => {
                self.use_plan(plan);
                self.replan_failed_at_s = None;
                true
            }
            Ok(None) => false,
            Err(e) => {
                if self.replan_failed_at_s.is_none() {
                    self.replan_error = Some(e);
                }
                self.replan_failed_at_s = Some(now_s);
                false
            }
        }
    }

    /// The error of a replan from the person that failed (the previous path kept), once per run of
    /// failures.
    pub fn take_replan_error(&mut self) -> Option<CoreError> {
        self.replan_error.take()
    }

    /// The path, sampled every `path_step_m`, when it changed since the last call.
    pub fn take_path(&mut self) -> Option<msgs::Path> {
        if !std::mem::take(&mut self.path_changed) {
            return None;
        }
        let plan = self.plan.as_ref()?;
        let goal_id = self.goal.as_ref().map_or("", |g| g.goal_id.as_str());
        Some(path_message(plan, self.config.path_step_m, goal_id))
    }

    /// The person's next targets at `now_s`, or `None` without a plan or a person. Speeds come from a fresh HMP
    /// forecast (its last speed held to the end of the configured horizon), else the person's current
    /// speed, or are `fixed_pace_mps` for everyone when that is set; any is raised to
    /// `min_speed_mps`, so that the targets always lead a person who stands still (before the robot's
    /// first pull, the HMP rightly predicts rest, and targets on the person would ask for no pull).
    /// A person who strayed beyond `replan_off_path_m` gets a new path first, or keeps the old one when
    /// none can be planned from where they are (see [`Self::take_replan_error`]).
    pub fn waypoints(&mut self, now_s: f64) -> Option<Result<msgs::Waypoints, CoreError>> {
        let person = self.person?;
        let (mut speeds, step_s) = match &self.forecast {
            _ if self.config.fixed_pace_mps > 0.0 => (
                vec![self.config.fixed_pace_mps; self.config.horizon_steps],
                self.config.step_s,
            ),
            Some(f) if now_s - f.received_s <= self.config.forecast_timeout_s => {
                (f.speeds_mps.clone(), f.step_s)
            }
            _ => (
                vec![person.speed_mps; self.config.horizon_steps],
                self.config.step_s,
            ),
        };
        // The waypoints span the human motion planner's horizon; beyond a shorter forecast its
        // last speed holds (the tension is assumed to stay, as the forecast itself assumes).
        let last = speeds.last().copied().unwrap_or(person.speed_mps);
        speeds.resize(self.config.horizon_steps, last);
        for v in &mut speeds {
            *v = v.max(self.config.min_speed_mps);
        }
        if self.watch.stopped() {
            return Some(Ok(self.no_waypoints(step_s)));
        }
        let mut selection = {
            let plan = self.plan.as_ref()?;
            self.selector
                .select(&plan.spline, person.position_m, &speeds, step_s)
        };
        if let Ok(s) = &selection
            && s.off_path_m > self.config.replan_off_path_m
            && self.replan_from_person(now_s)
        {
            self.watch.new_path(now_s);
            let plan = self.plan.as_ref()?;
            selection = self
                .selector
                .select(&plan.spline, person.position_m, &speeds, step_s);
        }
        // With the robot out of reach the pair is not being guided: the watch holds.
        if !self.robot_in_reach(now_s) {
            self.watch.hold(now_s);
        } else if let Ok(s) = &selection
            && self.watch_pair(now_s, person, s)
            && !self.watch.stopped()
        {
            let plan = self.plan.as_ref()?;
            selection = self
                .selector
                .select(&plan.spline, person.position_m, &speeds, step_s);
        }
        // A wait gives no waypoints, nor does a guide that stopped: the MPC stands the robot with the
        // leash gently taut.
        if self.watch.waiting() || self.watch.stopped() {
            return Some(Ok(self.no_waypoints(step_s)));
        }
        let plan = self.plan.as_ref()?;
        let lead_m = self.watch.lead_m(self.narrowed_lead_m(&selection));
        // Beyond the goal, the path's last direction goes on: the robot stops a lead ahead of the
        // person there rather than coming back onto them.
        let lead = |s_m: f64| {
            (lead_m > 0.0).then(|| {
                let length = plan.spline.length();
                let p = plan.spline.sample((s_m + lead_m).min(length));
                let beyond = (s_m + lead_m - length).max(0.0);
                let (sin, cos) = p.heading_rad.sin_cos();
                msgs::Vec2 {
                    x: p.x + beyond * cos,
                    y: p.y + beyond * sin,
                }
            })
        };
        Some(selection.map_err(CoreError::from).map(|s| {
            msgs::Waypoints {
                header: None,
                waypoints: s
                    .targets
                    .iter()
                    .map(|t| msgs::Waypoint {
                        position: Some(msgs::Vec2 { x: t.x_m, y: t.y_m }),
                        s_m: t.s_m,
                        lead: lead(t.s_m),
                    })
                    .collect(),
                step_s,
                ends_at_goal: s.ends_at_goal,
                remaining_m: s.remaining_m,
            }
        }))
    }

    /// The lead distance for the way ahead of `selection`, m: `lead_m` where the path is wide, down to
    /// `narrow_lead_m` where it is narrow (the least clearance from the map's obstacles, from the
    /// person's place to a lead beyond the last target), so that in a narrow room or door the pair
    /// keeps together.
    fn narrowed_lead_m(&self, selection: &Result<Selection, SelectError>) -> f64 {
        let c = &self.config;
        let (Some(plan), Some(planner), Ok(s)) = (&self.plan, &self.planner, selection) else {
            return c.lead_m;
        };
        if c.narrow_lead_m >= c.lead_m {
            return c.lead_m;
        }
        let to_m = s.targets.last().map_or(s.projection_s_m, |t| t.s_m) + c.lead_m;
        let steps = ((to_m - s.projection_s_m) / NARROW_SAMPLE_M)
            .ceil()
            .max(1.0) as usize;
        let length = plan.spline.length();
        let least_m = (0..=steps)
            .map(|k| (s.projection_s_m + k as f64 * NARROW_SAMPLE_M).min(length))
            .filter_map(|s_m| {
                let p = plan.spline.sample(s_m);
                planner.clearance_at(p.x, p.y)
            })
            .fold(f64::INFINITY, f64::min);
        let (lo, hi) = (c.narrow_clearance_m, c.wide_clearance_m);
        let wide = ((least_m - lo) / (hi - lo)).clamp(0.0, 1.0);
        c.narrow_lead_m + wide * (c.lead_m - c.narrow_lead_m)
    }

    /// Feeds the watch the pair's state along `selection` and carries out the recovery it begins:
    /// true when the path changed (select again) or the guide stopped.
    fn watch_pair(&mut self, now_s: f64, person: Person, selection: &Selection) -> bool {
        let Some(plan) = self.plan.as_ref() else {
            return false;
        };
        if let Some(goal) = &self.goal
            && let Ok((gx, gy)) = finite_xy(goal.position, "goal position")
        {
            let to_goal_m = (person.position_m.0 - gx).hypot(person.position_m.1 - gy);
            if selection.ends_at_goal && to_goal_m <= goal.tolerance_m {
                self.watch.arrive();
                return false;
            }
            // The person's estimate can pass through the goal's tolerance while they stand short of
            // it (a filter overshooting a person stopped dead): well away again, they are guided again.
            if self.watch.arrived() {
                if to_goal_m <= goal.tolerance_m + DEPART_MARGIN_M {
                    return false;
                }
                self.watch.depart(now_s);
            }
        }
        let s_p = selection.projection_s_m;
        // Along the path, signed: beyond either end of it, along its direction there (a path planned
        // from the person starts at them, and a robot behind them projects onto its start).
        let robot_lead_m = self.robot_m.map(|r| {
            let window = (s_p - ROBOT_SEARCH_M, s_p + ROBOT_SEARCH_M);
            let s_r = project(&plan.spline, r, Some(window)).0;
            let at = plan.spline.sample(s_r);
            let (sin, cos) = at.heading_rad.sin_cos();
            s_r - s_p + (r.0 - at.x) * cos + (r.1 - at.y) * sin
        });
        let pair = PairNow {
            now_s,
            remaining_m: selection.remaining_m,
            person_m: person.position_m,
            person_speed_mps: person.speed_mps,
            robot_lead_m,
            tension_n: self.tension_n,
        };
        let mut action = self.watch.update(&pair);
        // A replan with no path from the person goes on up the ladder; a re-lead without one keeps
        // the path and only shortens the lead.
        loop {
            match action {
                Action::Begin(r @ (Recovery::Replan | Recovery::Relead)) => {
                    match self.plan_from_person() {
                        Ok(Some(plan)) => {
                            self.use_plan(plan);
                            self.watch.new_path(now_s);
                            return true;
                        }
                        _ if r == Recovery::Replan => action = self.watch.failed(&pair),
                        _ => return false,
                    }
                }
                Action::Begin(Recovery::Stop) => return true,
                Action::Begin(Recovery::Wait) | Action::Guide => return false,
            }
        }
    }

    /// The waypoints of a guide that waits or stopped: none, so the MPC stands.
    fn no_waypoints(&self, step_s: f64) -> msgs::Waypoints {
        msgs::Waypoints {
            step_s,
            remaining_m: self.watch.remaining_m(),
            ..Default::default()
        }
    }

    /// The guide's status for `status/guide` (header left to the caller).
    pub fn guide_status(&self) -> msgs::GuideStatus {
        let Some(goal) = self.goal.as_ref().filter(|_| self.plan.is_some()) else {
            let mut s = msgs::GuideStatus::default();
            s.set_state(msgs::GuideState::NoGoal);
            if let Some(g) = &self.goal {
                s.goal_id = g.goal_id.clone();
            }
            return s;
        };
        msgs::GuideStatus {
            goal_id: goal.goal_id.clone(),
            ..self.watch.status()
        }
    }

    /// Answers a `PlanRequest` (a radius other than the configured one inflates the map afresh).
    pub fn answer(&mut self, request: &msgs::PlanRequest) -> msgs::PlanResponse {
        let started = Instant::now();
        let fail = |error: String| msgs::PlanResponse {
            error,
            planning_time_s: started.elapsed().as_secs_f64(),
            ..Default::default()
        };
        let (from, to) = match (
            finite_xy(request.start, "start"),
            finite_xy(request.goal, "goal"),
        ) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => return fail(e.to_string()),
        };
        let radius = request.inflation_radius_m;
        let result = if radius > 0.0 && (radius - self.config.robot_radius_m).abs() > 1e-9 {
            let Some(grid) = &self.map else {
                return fail(CoreError::NoMap.to_string());
            };
            if !radius.is_finite() {
                return fail(format!("inflation radius {radius} m is not finite"));
            }
            let params = crate::plan::PlanParams {
                radius_m: radius,
                ..self.config.plan_params()
            };
            GlobalPlanner::new(grid, &params).plan(from, to)
        } else {
            match self.planner.as_mut() {
                Some(p) => p.plan(from, to),
                None => return fail(CoreError::NoMap.to_string()),
            }
        };
        match result {
            Ok(plan) => msgs::PlanResponse {
                header: None,
                raw_length_m: plan.raw_length_m,
                smoothed_length_m: plan.length_m(),
                expanded: plan.expanded,
                path: Some(path_message(&plan, self.config.path_step_m, "")),
                error: String::new(),
                planning_time_s: started.elapsed().as_secs_f64(),
            },
            Err(e) => fail(e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person_at(x: f64, y: f64) -> msgs::HumanState {
        msgs::HumanState {
            position: Some(msgs::Vec2 { x, y }),
            velocity: Some(msgs::Vec2::default()),
            ..Default::default()
        }
    }

    fn robot_at(x: f64, y: f64) -> msgs::RobotState {
        msgs::RobotState {
            pose: Some(msgs::Pose2D {
                x,
                y,
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    /// A core on an open room, the person at (1, 1) and the goal at (4, 1): a straight path (along
    /// the cells' centres, y = 1.05).
    fn open_room(config: Config) -> PlannerCore {
        let grid = Grid::filled(60, 30, 0.1, Default::default(), 0).unwrap();
        core_on(&grid, config, (1.0, 1.0), (4.0, 1.0))
    }

    /// A core on `grid`, the person at `person` and the goal (tolerance 0.3 m) at `goal`.
    fn core_on(grid: &Grid, config: Config, person: (f64, f64), goal: (f64, f64)) -> PlannerCore {
        let mut core = PlannerCore::new(config);
        core.set_map(grid);
        core.on_person(&person_at(person.0, person.1)).unwrap();
        core.on_goal(&msgs::Goal {
            position: Some(msgs::Vec2 {
                x: goal.0,
                y: goal.1,
            }),
            tolerance_m: 0.3,
            ..Default::default()
        })
        .unwrap();
        core
    }

    #[test]
    fn a_silent_robot_is_out_of_reach_until_it_has_been_heard_again_for_the_rejoin_time() {
        let mut core = open_room(Config::default());
        let leash = msgs::LeashState {
            tension_n: 2.0,
            ..Default::default()
        };
        // Never heard yet, then heard every 20 ms: in reach (no rejoin wait at the start).
        assert!(core.robot_in_reach(0.0));
        for k in 0..50 {
            core.on_leash(&leash, k as f64 * 0.02).unwrap();
            assert!(core.robot_in_reach(k as f64 * 0.02 + 0.01));
        }
        // Silent past 0.5 s: out of reach.
        assert!(core.robot_in_reach(1.4));
        assert!(!core.robot_in_reach(1.6));
        // Heard again at 20 s: still held for the 2 s the loop needs to resume, then in reach.
        for k in 0..150 {
            let t = 20.0 + k as f64 * 0.02;
            core.on_leash(&leash, t).unwrap();
            assert_eq!(core.robot_in_reach(t), t >= 22.0 - 1e-9, "at {t} s");
        }
    }

    #[test]
    fn every_waypoint_leads_a_lead_distance_along_the_path_and_on_past_the_goal() {
        let config = Config::default();
        let mut core = open_room(config.clone());
        let check = |w: &msgs::Waypoints| {
            for p in &w.waypoints {
                let (at, lead) = (p.position.unwrap(), p.lead.expect("a lead point"));
                assert!(
                    (lead.x - at.x - config.lead_m).abs() < 0.05 && (lead.y - 1.0).abs() < 0.1,
                    "{at:?} leads from {lead:?}"
                );
            }
        };
        check(&core.waypoints(0.0).unwrap().unwrap());
        // Near the goal the lead points go on beyond it along the path's last direction.
        core.on_person(&person_at(3.6, 1.0)).unwrap();
        let w = core.waypoints(0.1).unwrap().unwrap();
        check(&w);
        assert!(w.waypoints.iter().all(|p| p.lead.unwrap().x > 4.5));
        // Without a lead distance, none.
        let mut core = open_room(Config {
            lead_m: 0.0,
            ..config
        });
        let w = core.waypoints(0.0).unwrap().unwrap();
        assert!(w.waypoints.iter().all(|p| p.lead.is_none()));
    }

    #[test]
    fn a_person_who_makes_no_progress_is_waited_for_replanned_re_led_then_stopped_with_a_reason() {
        let config = Config::default();
        let mut core = open_room(config.clone());
        core.on_robot(&robot_at(2.2, 1.05)).unwrap();
        assert!(core.take_path().is_some());
        let mut seen = Vec::new();
        let mut t = 0.0;
        while t < 25.0 {
            let w = core.waypoints(t).expect("a plan").expect("waypoints");
            let status = core.guide_status();
            let lead = w
                .waypoints
                .first()
                .and_then(|p| Some((p.lead?.x, p.position?.x)));
            let state = (status.state(), status.recovery());
            if seen.last().is_none_or(|(_, s, _, _)| *s != state) {
                let held = w
                    .waypoints
                    .iter()
                    .all(|p| (p.position.unwrap().x - 1.0).abs() < 1e-9);
                seen.push((t, state, held, lead));
            }
            t += 0.02;
        }
        use msgs::GuideRecovery as R;
        use msgs::GuideState as S;
        let states: Vec<_> = seen.iter().map(|s| s.1).collect();
        assert_eq!(
            states,
            [
                (S::Guiding, R::None),
                (S::Recovering, R::Wait),
                (S::Recovering, R::Replan),
                (S::Recovering, R::Relead),
                (S::Stopped, R::Stop),
            ],
            "{seen:?}"
        );
        // Guiding, the targets lead the person; waiting, there are none; the re-lead leads from 0.5 m
        // instead of 1.2 m; stopped, there are none.
        assert!(!seen[0].2 && seen[1].2 && !seen[2].2, "{seen:?}");
        let (lead, at) = seen[3].3.unwrap();
        assert!(
            (lead - at - config.guide.relead_lead_m).abs() < 0.05,
            "{seen:?}"
        );
        assert!(seen[4].2 && seen[4].3.is_none());
        assert!(core.take_path().is_some(), "the replans made new paths");
        let status = core.guide_status();
        assert_eq!(
            (status.stalls, status.waits, status.replans, status.releads),
            (1, 1, 1, 1)
        );
        assert!(status.detail.contains("no progress"), "{}", status.detail);
        assert_eq!(status.goal_id, "");
        // A new goal starts afresh.
        core.on_goal(&msgs::Goal {
            position: Some(msgs::Vec2 { x: 5.0, y: 2.0 }),
            tolerance_m: 0.3,
            goal_id: "again".into(),
            ..Default::default()
        })
        .unwrap();
        assert!(!core.waypoints(30.0).unwrap().unwrap().waypoints.is_empty());
        let status = core.guide_status();
        assert_eq!(
            (status.state(), status.stalls, status.goal_id.as_str()),
            (S::Guiding, 0, "again")
        );
    }

    #[test]
    fn a_person_ahead_of_the_robot_is_re_led_at_once_and_a_person_at_the_goal_has_arrived() {
        let mut core = open_room(Config::default());
        // The robot behind the person on the path.
        core.on_robot(&robot_at(0.3, 1.05)).unwrap();
        let mut t = 0.0;
        while core.guide_status().state() == msgs::GuideState::Guiding {
            core.waypoints(t).unwrap().unwrap();
            t += 0.02;
        }
        let s = core.guide_status();
        assert_eq!(
            (s.recovery(), s.cause()),
            (msgs::GuideRecovery::Relead, msgs::StallCause::PersonAhead)
        );
        assert!((t - 5.0).abs() < 0.1, "{t}");
        assert!(
            core.on_robot(&robot_at(f64::NAN, 0.0))
                .unwrap_err()
                .to_string()
                .contains("robot position")
        );
        assert!(
            core.on_leash(
                &msgs::LeashState {
                    tension_n: f64::INFINITY,
                    ..Default::default()
                },
                t
            )
            .is_err()
        );
        core.on_person(&person_at(3.9, 1.05)).unwrap();
        core.waypoints(t).unwrap().unwrap();
        assert_eq!(core.guide_status().state(), msgs::GuideState::Arrived);
    }

    #[test]
    fn in_a_narrow_corridor_the_robot_leads_from_closer() {
        // 10 m long, walls but for a door-wide corridor, 0.8 m (rows 16..24 of 0.1 m cells): its
        // middle is about 0.45 m from the walls, half way between narrow (0.3) and wide (0.6).
        let mut grid = Grid::filled(100, 40, 0.1, Default::default(), 0).unwrap();
        for c in 0..100 {
            for r in (0..16).chain(24..40) {
                grid.set(c, r, 100);
            }
        }
        let config = Config::default();
        let mut core = core_on(&grid, config.clone(), (1.0, 2.0), (9.0, 2.0));
        let w = core.waypoints(0.0).unwrap().unwrap();
        for p in &w.waypoints {
            let (at, lead) = (p.position.unwrap(), p.lead.unwrap());
            let ahead = (lead.x - at.x).hypot(lead.y - at.y);
            let between = 0.5 * (config.narrow_lead_m + config.lead_m);
            assert!((ahead - between).abs() < 0.15, "{at:?} leads from {lead:?}");
        }
        // Never narrowed when the narrow lead is the lead.
        let never = Config {
            narrow_lead_m: config.lead_m,
            ..config.clone()
        };
        let mut core = core_on(&grid, never, (1.0, 2.0), (9.0, 2.0));
        let w = core.waypoints(0.0).unwrap().unwrap();
        let p = &w.waypoints[0];
        assert!((p.lead.unwrap().x - p.position.unwrap().x - config.lead_m).abs() < 0.05);
        let bad = Config {
            wide_clearance_m: 0.2,
            ..config
        };
        assert_eq!(bad.validate().unwrap_err().key, "planner.wide_clearance_m");
    }

    #[test]
    fn a_person_where_no_path_starts_keeps_the_old_path_and_the_failure_is_said_once() {
        // 10 m x 6 m of 0.1 m cells; a closed box of walls, 2.5 m across, off the way at the top.
        let mut grid = Grid::filled(100, 60, 0.1, Default::default(), 0).unwrap();
        for i in 0..=25 {
            for (c, r) in [(30 + i, 30), (30 + i, 55), (30, 30 + i), (55, 30 + i)] {
                grid.set(c, r, 100);
            }
        }
        let mut core = core_on(&grid, Config::default(), (1.0, 1.0), (9.0, 1.0));
        assert!(core.take_path().is_some());
        assert!(matches!(core.waypoints(0.0), Some(Ok(_))));
        // The person is found inside the box: 3 m off the path, and no path leaves it.
        core.on_person(&person_at(4.25, 4.25)).unwrap();
        let w = core.waypoints(0.1).expect("a plan").expect("the old path");
        assert!(!w.waypoints.is_empty());
        assert!(core.take_path().is_none(), "the old path is kept");
        let e = core.take_replan_error().expect("the failure is reported");
        assert!(
            matches!(e, CoreError::Plan(PlanError::Unreachable(..))),
            "{e}"
        );
        // Within the retry interval nothing is tried or said again; after it, tried but not said.
        assert!(matches!(core.waypoints(0.5), Some(Ok(_))));
        assert!(matches!(core.waypoints(1.2), Some(Ok(_))));
        assert!(core.take_replan_error().is_none());
        // Out of the box, a replan succeeds and a later failure is said again.
        core.on_person(&person_at(6.0, 3.0)).unwrap();
        assert!(matches!(core.waypoints(2.5), Some(Ok(_))));
        assert!(core.take_path().is_some(), "a new path from the person");
        core.on_person(&person_at(4.25, 4.25)).unwrap();
        assert!(matches!(core.waypoints(4.0), Some(Ok(_))));
        assert!(core.take_replan_error().is_some());
    }
}
