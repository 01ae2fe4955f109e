//! One robot, its leash and one person on a map, stepped at a fixed rate.

use std::sync::Arc;

use bvip_grid::Grid;

use crate::leash::{Drive, Leash};
use crate::noise::Noise;
use crate::params::SimParams;
use crate::person::Person;
use crate::robot::Robot;
use crate::sensors::{SensorFrame, Sensors};
use crate::{Pose, SimError, Twist, wrap_angle};

/// What the gateway asks of the leash motor.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LeashTarget {
    /// Target tension, N.
    pub tension_n: f64,
    /// Longest length the motor may pay out, m (0: the leash's maximum).
    pub length_m: f64,
}

/// A contact begins when a body touches an obstacle after at least this long clear of every one, s: a
/// body sliding along a wall, whose gait sways it on and off it, makes one contact, not one per sway.
pub const CONTACT_GAP_S: f64 = 0.5;

/// Collision events (a contact that begins, see [`CONTACT_GAP_S`]), robot and person separately.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Collisions {
    /// Times the robot ran into an obstacle.
    pub robot: u64,
    /// Times the person walked into an obstacle.
    pub person: u64,
    /// Times the robot touched a pedestrian of the crowd.
    pub robot_pedestrian: u64,
    /// Times the guided person touched a pedestrian of the crowd.
    pub person_pedestrian: u64,
}

/// The simulator's ground truth after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time, s.
    pub t_s: f64,
    /// Robot pose.
    pub robot_pose: Pose,
    /// Robot body twist.
    pub robot_twist: Twist,
    /// The command applied this step (body twist).
    pub command: Twist,
    /// Person position, m (map frame). NaN when the world has no person.
    pub person_position_m: (f64, f64),
    /// Person velocity, m/s (map frame).
    pub person_velocity_mps: (f64, f64),
    /// Line tension over the step, N.
    pub tension_n: f64,
    /// Reeled length at the end of the step, m.
    pub leash_length_m: f64,
    /// Unit vector from the attachment point towards the person's hand at the end of the step (map frame
    /// x, y, z); under an external force, the force's direction.
    pub leash_direction: (f64, f64, f64),
    /// True when the line is slack.
    pub slack: bool,
    /// Motor current, A.
    pub motor_current_a: f64,
    /// Rate of the reeled length, m/s (what the motor's encoder sees).
    pub leash_length_rate_mps: f64,
    /// Rate of the leash direction's yaw in the map frame, rad/s (what a gyro on the leash sees).
    pub leash_yaw_rate_radps: f64,
    /// Collision events so far.
    pub collisions: Collisions,
}

/// The world.
#[derive(Debug, Clone)]
pub struct World {
    params: SimParams,
    grid: Arc<Grid>,
    dynamics_noise: Noise,
    sensors: Sensors,
    t_s: f64,
    robot_pose: Pose,
    robot: Robot,
    leash: Leash,
    person: Option<Person>,
    external_force_n: Option<(f64, f64)>,
    robot_contact: ContactCounter,
    person_contact: ContactCounter,
    robot_pedestrian_contact: ContactCounter,
    person_pedestrian_contact: ContactCounter,
    /// How far each pedestrian of the crowd has walked along their route, m.
    crowd_walked_m: Vec<f64>,
    /// The person has let go of the leash: its end is free, and they no longer feel its pull.
    let_go: bool,
    /// The crowd's clock, s: it starts when the robot first moves (the walk's start), so a scripted
    /// scene plays the same however long the guide took to set off.
    crowd_t_s: Option<f64>,
    collisions: Collisions,
    last: Option<Truth>,
}

impl World {
    /// A world on `grid` with the robot at `robot_start` and, if given, the person standing at
    /// `person_start` (m) holding the leash. Parameters are validated; starts must be on free space.
    pub fn new(
        params: SimParams,
        grid: Arc<Grid>,
        robot_start: Pose,
        person_start: Option<(f64, f64)>,
    ) -> Result<Self, SimError> {
        params.validate()?;
        if !grid.disc_is_free(robot_start.x, robot_start.y, params.robot.radius_m) {
            return Err(SimError::BlockedStart {
                what: "robot",
                x: robot_start.x,
                y: robot_start.y,
            });
        }
        let person = match person_start {
            Some((x, y)) => {
                if !grid.disc_is_free(x, y, params.person.radius_m) {
                    return Err(SimError::BlockedStart {
                        what: "person",
                        x,
                        y,
                    });
                }
                let (ax, ay) =
                    robot_start.transform(params.leash.attach_x_m, params.leash.attach_y_m);
                Some(Person::new((x, y), (ay - y).atan2(ax - x)))
            }
            None => None,
        };
        let sensors = Sensors::new(&params.sensors, &grid, params.seed ^ 0x5e45_0e5e);
        let leash = Leash::new(&params.leash, params.leash.max_length_m);
        let crowd_walked_m = vec![0.0; params.crowd.len()];
        Ok(Self {
            dynamics_noise: Noise::new(params.seed),
            sensors,
            params,
            grid,
            t_s: 0.0,
            robot_pose: robot_start,
            robot: Robot::default(),
            leash,
            person,
            external_force_n: None,
            robot_contact: ContactCounter::default(),
            person_contact: ContactCounter::default(),
            robot_pedestrian_contact: ContactCounter::default(),
            person_pedestrian_contact: ContactCounter::default(),
            crowd_walked_m,
            crowd_t_s: None,
            let_go: false,
            collisions: Collisions::default(),
            last: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The map.
    pub fn grid(&self) -> &Arc<Grid> {
        &self.grid
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Where the crowd's pedestrians are now: (x, y, radius), m, map frame; those not in the scene
    /// left out.
    pub fn pedestrians_m(&self) -> Vec<(f64, f64, f64)> {
        self.params
            .crowd
            .iter()
            .zip(&self.crowd_walked_m)
            .filter(|(p, _)| self.crowd_t_s.is_some_and(|t| t >= p.start_s))
            .filter_map(|(p, &walked)| {
                p.position_after(walked)
                    .map(|((x, y), _)| (x, y, p.radius_m))
            })
            .collect()
    }

    /// Walks the crowd one step of `dt_s`: each pedestrian on, unless they yield and the robot or the
    /// guided person is in their way.
    fn walk_crowd(&mut self, dt_s: f64) {
        if self.crowd_t_s.is_none() && self.robot.twist.vx.hypot(self.robot.twist.vy) > 0.05 {
            self.crowd_t_s = Some(0.0);
        }
        let Some(t_s) = self.crowd_t_s.as_mut() else {
            return;
        };
        *t_s += dt_s;
        let t_s = *t_s;
        let robot = (
            (self.robot_pose.x, self.robot_pose.y),
            self.params.robot.radius_m,
        );
        let person = self
            .person
            .as_ref()
            .map(|h| (h.position_m, self.params.person.radius_m));
        for (p, walked) in self.params.crowd.iter().zip(&mut self.crowd_walked_m) {
            if t_s < p.start_s {
                continue;
            }
            let blocked = p.yields
                && p.position_after(*walked).is_some_and(|(at, heading)| {
                    std::iter::once(robot)
                        .chain(person)
                        .any(|(body, r)| p.blocked_by(at, heading, body, r))
                });
            if !blocked {
                *walked += p.speed_mps * dt_s;
            }
        }
    }

    /// The person, if the world has one.
    pub fn person(&self) -> Option<&Person> {
        self.person.as_ref()
    }

    /// The person lets go of the leash (or falls and drops it): from now on its end is free, the motor
    /// reels it in, and the person feels no pull.
    pub fn let_go(&mut self) {
        self.let_go = true;
    }

    /// Applies a force (map frame, N) to the robot instead of the leash, as the paper's force device
    /// does when the RDM data are collected; `None` gives the robot back to the leash.
    pub fn set_external_force(&mut self, force_n: Option<(f64, f64)>) {
        self.external_force_n = force_n.filter(|f| f.0.is_finite() && f.1.is_finite());
    }

    /// Map-frame position of the leash's attachment point, m.
    pub fn attachment_point(&self) -> (f64, f64) {
        self.robot_pose
            .transform(self.params.leash.attach_x_m, self.params.leash.attach_y_m)
    }

    /// The line from the attachment point to `person`'s hand: its unit direction (map frame x, y, z) and
    /// its length, m.
    fn line_to(&self, person: &Person) -> ((f64, f64, f64), f64) {
        let attach = self.attachment_point();
        let leash = &self.params.leash;
        let dx = person.position_m.0 - attach.0;
        let dy = person.position_m.1 - attach.1;
        let dz = leash.hand_height_m - leash.attach_height_m;
        let distance = (dx * dx + dy * dy + dz * dz).sqrt();
        ((dx / distance, dy / distance, dz / distance), distance)
    }

    /// Advances one step with body twist `command` and leash target `leash`. Non-finite command fields
    /// count as zero (the gateway rejects them before this; the simulator must not be poisoned).
    pub fn step(&mut self, command: Twist, leash: LeashTarget) -> Truth {
        self.advance(command, Drive::Tension(leash.tension_n), leash.length_m)
    }

    /// Advances one step with body twist `command` and the leash motor driven by raw current `current_a`
    /// (A), the length capped at `length_m` (0: the leash's maximum): for an outer tension loop.
    pub fn step_current(&mut self, command: Twist, current_a: f64, length_m: f64) -> Truth {
        self.advance(command, Drive::Current(current_a), length_m)
    }

    fn advance(&mut self, command: Twist, drive: Drive, length_m: f64) -> Truth {
        let p = &self.params;
        let dt = p.step_s;
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let command = Twist {
            vx: finite(command.vx),
            vy: finite(command.vy),
            wz: finite(command.wz),
        };

        // The leash: geometry, then the motor and the line.
        let held = self.person.as_ref().filter(|_| !self.let_go);
        let (mut direction, force_on_robot, force_on_person) = match (held, self.external_force_n) {
            (_, Some(f)) => {
                let mag = f.0.hypot(f.1);
                self.leash.tension_n = mag;
                self.leash.slack = mag <= 0.0;
                let dir = if mag > 0.0 {
                    (f.0 / mag, f.1 / mag, 0.0)
                } else {
                    (0.0, 0.0, 0.0)
                };
                (dir, f, (0.0, 0.0))
            }
            (Some(person), None) => {
                let (e, distance) = self.line_to(person);
                self.leash.step(&p.leash, dt, drive, length_m, distance);
                let t = self.leash.tension_n;
                (e, (t * e.0, t * e.1), (-t * e.0, -t * e.1))
            }
            (None, None) => {
                self.leash.step(&p.leash, dt, drive, length_m, 0.0);
                ((0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
            }
        };
        if !direction.0.is_finite() {
            direction = (0.0, 0.0, 0.0);
        }

        // The robot.
        let pull_body = self.robot_pose.to_body(force_on_robot.0, force_on_robot.1);
        self.robot
            .step(&p.robot, dt, command, pull_body, &mut self.dynamics_noise);
        let tw = self.robot.twist;
        let (s, c) = self.robot_pose.yaw.sin_cos();
        let velocity = (c * tw.vx - s * tw.vy, s * tw.vx + c * tw.vy);
        let (pos, contact) = sweep(
            &self.grid,
            (self.robot_pose.x, self.robot_pose.y),
            velocity,
            dt,
            p.robot.radius_m,
        );
        self.robot_pose = Pose {
            x: pos.0,
            y: pos.1,
            yaw: wrap_angle(self.robot_pose.yaw + tw.wz * dt),
        };
        if self.robot_contact.step(contact, dt) {
            self.collisions.robot += 1;
        }

        // The person.
        if let Some(person) = &mut self.person {
            let v = person.step(&p.person, dt, force_on_person, &mut self.dynamics_noise);
            let (pos, contact) = sweep(&self.grid, person.position_m, v, dt, p.person.radius_m);
            person.position_m = pos;
            if contact == Contact::Stopped {
                person.stop();
            }
            if self.person_contact.step(contact, dt) {
                self.collisions.person += 1;
            }
        }

        // The leash's sensors read the line where it is at the end of the step: aimed at the hand's new
        // place and paid out as far as the person has pulled it. The force above acted along the line as it
        // was at the start of the step (explicit Euler); read there, the leash would be one step older than
        // the robot's pose it is combined with. Paying out here is what the next step would do first, so
        // the motion is the same either way.
        if let (Some(person), None, false) = (&self.person, self.external_force_n, self.let_go) {
            let (e, distance) = self.line_to(person);
            self.leash.pay_out(&p.leash, length_m, distance);
            if e.0.is_finite() && e.1.is_finite() && e.2.is_finite() {
                direction = e;
            }
        }

        self.t_s += dt;
        // The crowd walks its routes whatever the robot does; a body overlapping a pedestrian's is a
        // contact, counted as the obstacles' are.
        if !self.params.crowd.is_empty() {
            self.walk_crowd(dt);
            let p = &self.params;
            let crowd = self.pedestrians_m();
            let touches = |(x, y): (f64, f64), r: f64| {
                crowd
                    .iter()
                    .any(|&(px, py, pr)| (px - x).hypot(py - y) < pr + r)
            };
            let contact = |touching: bool| {
                if touching {
                    Contact::Stopped
                } else {
                    Contact::Free
                }
            };
            let robot = touches((self.robot_pose.x, self.robot_pose.y), p.robot.radius_m);
            if self.robot_pedestrian_contact.step(contact(robot), dt) {
                self.collisions.robot_pedestrian += 1;
            }
            let person = self
                .person
                .as_ref()
                .is_some_and(|h| touches(h.position_m, p.person.radius_m));
            if self.person_pedestrian_contact.step(contact(person), dt) {
                self.collisions.person_pedestrian += 1;
            }
        }
        let truth = Truth {
            t_s: self.t_s,
            robot_pose: self.robot_pose,
            robot_twist: self.robot.twist,
            command,
            person_position_m: self
                .person
                .as_ref()
                .map_or((f64::NAN, f64::NAN), |h| h.position_m),
            person_velocity_mps: self
                .person
                .as_ref()
                .map_or((f64::NAN, f64::NAN), |h| h.velocity_mps),
            tension_n: self.leash.tension_n,
            leash_length_m: self.leash.length_m,
            leash_direction: direction,
            slack: self.leash.slack,
            motor_current_a: self.leash.motor_current_a(),
            leash_length_rate_mps: 0.0,
            leash_yaw_rate_radps: 0.0,
            collisions: self.collisions,
        };
        // Rates as the encoder and the gyro see them: the change since the last step.
        let truth = match &self.last {
            Some(prev) => Truth {
                leash_length_rate_mps: (truth.leash_length_m - prev.leash_length_m) / dt,
                leash_yaw_rate_radps: if direction.0 == 0.0 && direction.1 == 0.0 {
                    0.0
                } else {
                    wrap_angle(
                        direction.1.atan2(direction.0)
                            - prev.leash_direction.1.atan2(prev.leash_direction.0),
                    ) / dt
                },
                ..truth
            },
            None => truth,
        };
        self.last = Some(truth);
        truth
    }

    /// The truth after the last step, if any.
    pub fn truth(&self) -> Option<&Truth> {
        self.last.as_ref()
    }

    /// What the robot's sensors read now (noisy); the LiDAR scan is present when one is due.
    pub fn sense(&mut self) -> Option<SensorFrame> {
        let truth = self.last?;
        let mut bodies = self.pedestrians_m();
        if truth.person_position_m.0.is_finite() {
            let (x, y) = truth.person_position_m;
            bodies.push((x, y, self.params.person.radius_m));
        }
        Some(self.sensors.read(&self.params, &self.grid, &truth, &bodies))
    }
}

/// When one body's contacts begin.
#[derive(Debug, Clone, Copy)]
struct ContactCounter {
    /// Time since the body last touched an obstacle, s.
    clear_s: f64,
}

impl Default for ContactCounter {
    fn default() -> Self {
        Self {
            clear_s: f64::INFINITY,
        }
    }
}

impl ContactCounter {
    /// Records a step of `dt_s` that met the obstacles as `contact`; true when a contact begins.
    fn step(&mut self, contact: Contact, dt_s: f64) -> bool {
        let touching = contact != Contact::Free;
        let begins = touching && self.clear_s >= CONTACT_GAP_S;
        self.clear_s = if touching { 0.0 } else { self.clear_s + dt_s };
        begins
    }
}

/// How a body's motion met the obstacles in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Contact {
    /// It moved freely.
    Free,
    /// It touched an obstacle and slid along it.
    Slid,
    /// It touched an obstacle and could not move on.
    Stopped,
}

/// Moves a disc of `radius_m` from `from` with `velocity` for `dt_s`, in sub-steps no longer than a
/// quarter of a cell or of the radius: it never tunnels through a wall. A sub-step that would enter an
/// obstacle slides instead along whichever map axis stays free (the one with the longer move), as a
/// body brushing a wall does; with neither free it stops there. Stopping dead at every touch instead held
/// a person whose gait swayed them against a wall in place while the leash pulled them along it: one
/// brush counted as a contact on every other step.
fn sweep(
    grid: &Grid,
    from: (f64, f64),
    velocity: (f64, f64),
    dt_s: f64,
    radius_m: f64,
) -> ((f64, f64), Contact) {
    let (dx, dy) = (velocity.0 * dt_s, velocity.1 * dt_s);
    let length = dx.hypot(dy);
    if !(length.is_finite()) || length == 0.0 {
        return (from, Contact::Free);
    }
    let max_sub = 0.25 * grid.resolution_m().min(radius_m);
    let n = (length / max_sub).ceil().max(1.0) as usize;
    let (sx, sy) = (dx / n as f64, dy / n as f64);
    let free = |p: (f64, f64)| grid.disc_is_free(p.0, p.1, radius_m);
    let mut at = from;
    let mut contact = Contact::Free;
    for _ in 0..n {
        let next = (at.0 + sx, at.1 + sy);
        if free(next) {
            at = next;
            continue;
        }
        let along_x = (at.0 + sx, at.1);
        let along_y = (at.0, at.1 + sy);
        let slides = if sx.abs() >= sy.abs() {
            [(along_x, sx), (along_y, sy)]
        } else {
            [(along_y, sy), (along_x, sx)]
        };
        match slides
            .into_iter()
            .find(|(p, step)| *step != 0.0 && free(*p))
        {
            Some((p, _)) => {
                at = p;
                contact = Contact::Slid;
            }
            None => return (at, Contact::Stopped),
        }
    }
    (at, contact)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 4 m × 4 m of 0.1 m cells, the top row a wall (y ≥ 3.9).
    fn walled() -> Grid {
        let mut grid = Grid::filled(40, 40, 0.1, Default::default(), 0).unwrap();
        for col in 0..40 {
            grid.set(col, 39, 100);
        }
        grid
    }

    #[test]
    fn a_contact_begins_only_after_the_body_was_clear_for_the_gap() {
        let mut c = ContactCounter::default();
        let dt = 0.002;
        assert!(c.step(Contact::Slid, dt), "the first touch");
        assert!(!c.step(Contact::Slid, dt), "still touching");
        // Swaying off and back within the gap: the same contact.
        for _ in 0..100 {
            assert!(!c.step(Contact::Free, dt));
        }
        assert!(!c.step(Contact::Slid, dt));
        // Clear for the whole gap: a new one.
        let clear_steps = (CONTACT_GAP_S / dt).ceil() as usize + 1;
        for _ in 0..clear_steps {
            assert!(!c.step(Contact::Free, dt));
        }
        assert!(c.step(Contact::Slid, dt));
    }

    #[test]
    fn a_disc_slides_along_a_wall_it_brushes_and_stops_at_one_it_faces() {
        let grid = walled();
        // Touching the wall (centre 0.25 m below it), moving along it and a little into it.
        let (at, contact) = sweep(&grid, (1.0, 3.64), (1.0, 0.2), 0.1, 0.25);
        assert_eq!(contact, Contact::Slid);
        assert!((at.0 - 1.1).abs() < 1e-9, "{at:?}");
        assert!(
            at.1 <= 3.65 && grid.disc_is_free(at.0, at.1, 0.25),
            "{at:?}"
        );
        // Straight into it: no axis stays free.
        let (at, contact) = sweep(&grid, (1.0, 3.64), (0.0, 1.0), 0.1, 0.25);
        assert_eq!(contact, Contact::Stopped);
        assert!((at.0 - 1.0).abs() < 1e-12 && at.1 <= 3.65, "{at:?}");
        // In the open, free.
        let (at, contact) = sweep(&grid, (1.0, 1.0), (1.0, 1.0), 0.1, 0.25);
        assert_eq!(contact, Contact::Free);
        assert!((at.0 - 1.1).abs() < 1e-9 && (at.1 - 1.1).abs() < 1e-9);
    }
}
