//! The models linearised along the previous plan: the nominal inputs per block and the HMP's and
//! RDM's rollout sensitivities to them. This is the expensive half of a period (the two Clarabel
//! solves are the cheap one), so it can run a period ahead, as a real-time iteration's preparation
//! phase: right after a period's commands are out, from the histories as they stand and one predicted
//! step under the commands just sent, ready before the next sample arrives. That period then only
//! builds and solves the two subproblems (the feedback phase) on its fresh state. The sensitivities
//! need not be made every period: [`renominalise`] runs only the two nominal rollouts and keeps the
//! Jacobians of an earlier linearisation.

use std::ops::Range;

use bvip_models::features;
use bvip_models::model::{PredictError, WindowModel};
use bvip_models::online::OnlinePredictor;
use bvip_models::rollout::{Sensitivity, rollout_window, sensitivity_window};
use bvip_msgs as msgs;
use bvip_types::{Twist, Vector2};

use crate::human::{block_ranges, norm, per_step};

/// Why the models could not be linearised; each names the model (`HMP`, `RDM`).
#[derive(Debug, thiserror::Error)]
pub enum LinearisationError {
    /// The model refused its inputs or failed to run.
    #[error("{model}: {source}")]
    Model {
        /// `HMP` or `RDM`.
        model: &'static str,
        /// What the model said.
        #[source]
        source: PredictError,
    },
    /// The model is streamed: its rollout sensitivities cannot run batched.
    #[error("{model}: the planner needs a window model")]
    NotWindow {
        /// `HMP` or `RDM`.
        model: &'static str,
    },
    /// The RDM's thread panicked.
    #[error("RDM: its linearisation thread panicked")]
    Panicked,
    /// Kept sensitivities do not fit the rollout they are paired with.
    #[error("{model}: the kept sensitivity has {kept} values per column, the rollout {rollout}")]
    KeptMismatch {
        /// `HMP` or `RDM`.
        model: &'static str,
        /// Values per column of the kept Jacobian.
        kept: usize,
        /// Values of the rollout.
        rollout: usize,
    },
}

fn model_error(model: &'static str) -> impl Fn(PredictError) -> LinearisationError {
    move |source| LinearisationError::Model { model, source }
}

/// The plan a linearisation follows, one value per step from the period it was made in (the previous
/// plan), or none.
#[derive(Debug, Clone, Copy)]
pub struct Previous<'a> {
    /// Force on the person per step, map frame, N.
    pub forces: &'a [Vector2],
    /// Robot offset from the person per step, m.
    pub offsets: &'a [Vector2],
    /// Velocity command per step.
    pub commands: &'a [Twist],
}

/// What the linearisation needs of now.
#[derive(Debug, Clone, Copy)]
pub struct Now {
    /// The force on the person, map frame, N.
    pub force: Vector2,
    /// The robot's offset from the person, m.
    pub offset: Vector2,
    /// The command being executed.
    pub command: Twist,
    /// The leash's force on the robot, body frame, N (held over the robot's horizon).
    pub force_on_robot: Vector2,
}

impl Now {
    /// From the located person and robot, the leash, and the command being executed.
    pub fn from_states(
        person: &msgs::HumanState,
        robot: &msgs::RobotState,
        leash: &msgs::LeashState,
        command: Twist,
    ) -> Self {
        let x0 = person.position.unwrap_or_default();
        let pose = robot.pose.unwrap_or_default();
        let (fx, fy) = features::force_on_human_map(leash, pose.yaw);
        let (rx, ry) = features::force_on_robot_body(leash);
        Self {
            force: Vector2::new(fx, fy),
            offset: Vector2::new(pose.x - x0.x, pose.y - x0.y),
            command,
            force_on_robot: Vector2::new(rx, ry),
        }
    }
}

/// The horizons and blocks of the two planners, and the HMP's linearisation floor.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// M_h, steps.
    pub human_steps: usize,
    /// Blocks of the human plan.
    pub human_blocks: usize,
    /// M_r, steps.
    pub robot_steps: usize,
    /// Blocks of the robot plan.
    pub robot_blocks: usize,
    /// The HMP is linearised about at least this pull, N.
    pub force_floor_n: f64,
}

/// The nominal inputs of a period, per block: the previous plan shifted by one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Nominals {
    /// The human plan's blocks, as ranges of future rows.
    pub ranges_h: Vec<Range<usize>>,
    /// Nominal force per block, raised to the floor, N.
    pub force: Vec<Vector2>,
    /// Nominal robot offset per block, m.
    pub offset: Vec<Vector2>,
    /// The robot plan's blocks.
    pub ranges_r: Vec<Range<usize>>,
    /// Nominal command per block.
    pub command: Vec<Twist>,
    /// The RDM's future rows' leash force, body frame, N.
    pub force_on_robot: Vector2,
}

/// Per-block nominal values: `previous` shifted by one step, else `now` everywhere.
fn nominal<T: Copy>(previous: Option<&[T]>, now: T, ranges: &[Range<usize>]) -> Vec<T> {
    ranges
        .iter()
        .map(|r| match previous {
            Some(p) if !p.is_empty() => p[(r.start + 1).min(p.len() - 1)],
            _ => now,
        })
        .collect()
}

/// The nominal inputs of the period that follows `previous`.
pub fn nominals(previous: Option<Previous<'_>>, now: &Now, shape: &Shape) -> Nominals {
    let ranges_h = block_ranges(shape.human_steps - 1, shape.human_blocks);
    let mut force = nominal(previous.map(|p| p.forces), now.force, &ranges_h);
    let floor = shape.force_floor_n;
    for f in &mut force {
        // Linearise about a pull the person answers: at or below their threshold the HMP is
        // flat, and a plan linearised there sees no use in pulling (it would stay at F_min for
        // good). A slack leash has no direction: its current bearing is taken.
        let n = norm(*f);
        if n < floor {
            let (dir, len) = if n > 1e-6 {
                (*f, n)
            } else {
                (now.offset, norm(now.offset).max(1e-6))
            };
            *f = Vector2::new(floor * dir.x / len, floor * dir.y / len);
        }
    }
    let offset = nominal(previous.map(|p| p.offsets), now.offset, &ranges_h);
    let ranges_r = block_ranges(shape.robot_steps - 1, shape.robot_blocks);
    let command = nominal(previous.map(|p| p.commands), now.command, &ranges_r);
    Nominals {
        ranges_h,
        force,
        offset,
        ranges_r,
        command,
        force_on_robot: now.force_on_robot,
    }
}

/// The rows the models see between their history and the period a linearisation is for: none for
/// the period now; for the next period, the step the commands just sent will make.
#[derive(Debug, Clone, Copy)]
pub struct Ahead {
    /// The force on the person commanded, map frame, N (the HMP's row).
    pub force: Vector2,
    /// The command sent (vx, vy, wz) and the leash's force on the robot, body frame, N (the RDM's row).
    pub robot_row: [f64; 5],
}

impl Ahead {
    /// The step after `now` under the pull `force` (map frame, N) and the command being executed.
    pub fn after(now: &Now, force: Vector2) -> Self {
        let (u, f) = (now.command, now.force_on_robot);
        Self {
            force,
            robot_row: [u.vx, u.vy, u.wz, f.x, f.y],
        }
    }
}

/// The HMP's exogenous channels the human motion planner decides: the force on the person (x, y).
const HMP_CONTROLS: [usize; 2] = [0, 1];
/// The RDM's exogenous channels the robot motion planner decides: the command (vx, vy, wz).
const RDM_CONTROLS: [usize; 3] = [0, 1, 2];

/// The largest batches [`linearise`] runs on the HMP and the RDM for `shape`: the nominal rollout and
/// one per block and decided channel.
pub fn largest_batches(shape: &Shape) -> (usize, usize) {
    (
        1 + shape.human_blocks * HMP_CONTROLS.len(),
        1 + shape.robot_blocks * RDM_CONTROLS.len(),
    )
}

/// What the rollouts of [`linearise`] and [`renominalise`] start from: each model's window now, its
/// exogenous inputs along `nominals` and the blocks they are perturbed over, `ahead` rows first.
struct RolloutInputs<'a> {
    /// Rows of `ahead` before the period's own (0 or 1).
    skip: usize,
    /// The HMP's window model, its window now, and its rollout's steps (M_h + skip).
    hmp: (&'a WindowModel, Vec<f32>, usize),
    /// The RDM's, over M_r + skip.
    rdm: (&'a WindowModel, Vec<f32>, usize),
    /// The HMP's future rows' force, [M_h + skip - 1, 2].
    exo_h: Vec<f32>,
    /// The RDM's future rows' command and force, [M_r + skip - 1, 5].
    exo_r: Vec<f32>,
    ranges_h: Vec<Range<usize>>,
    ranges_r: Vec<Range<usize>>,
}

impl<'a> RolloutInputs<'a> {
    /// An error names the model.
    fn new(
        hmp: &'a OnlinePredictor,
        rdm: &'a OnlinePredictor,
        nominals: &Nominals,
        shape: &Shape,
        ahead: Option<&Ahead>,
    ) -> Result<Self, LinearisationError> {
        let (m, m_r) = (shape.human_steps, shape.robot_steps);
        let skip = usize::from(ahead.is_some());
        let shifted = |ranges: &[Range<usize>]| -> Vec<Range<usize>> {
            ranges
                .iter()
                .map(|r| r.start + skip..r.end + skip)
                .collect()
        };
        let window_of = |model: &'a OnlinePredictor, name: &'static str| {
            model
                .window_inputs()
                .map_err(model_error(name))?
                .ok_or(LinearisationError::NotWindow { model: name })
        };
        let (hmp_model, hmp_window) = window_of(hmp, "HMP")?;
        let (rdm_model, rdm_window) = window_of(rdm, "RDM")?;
        let mut exo_h: Vec<f32> = Vec::with_capacity(2 * m);
        let mut exo_r: Vec<f32> = Vec::with_capacity(5 * m_r);
        if let Some(a) = ahead {
            exo_h.extend([a.force.x as f32, a.force.y as f32]);
            exo_r.extend(a.robot_row.map(|v| v as f32));
        }
        exo_h.extend(
            per_step(&nominals.force, &nominals.ranges_h, m - 1)
                .iter()
                .flat_map(|f| [f.x as f32, f.y as f32]),
        );
        let (frx, fry) = (
            nominals.force_on_robot.x as f32,
            nominals.force_on_robot.y as f32,
        );
        exo_r.extend(
            per_step(&nominals.command, &nominals.ranges_r, m_r - 1)
                .iter()
                .flat_map(|u| [u.vx as f32, u.vy as f32, u.wz as f32, frx, fry]),
        );
        Ok(Self {
            skip,
            hmp: (hmp_model, hmp_window, m + skip),
            rdm: (rdm_model, rdm_window, m_r + skip),
            exo_h,
            exo_r,
            ranges_h: shifted(&nominals.ranges_h),
            ranges_r: shifted(&nominals.ranges_r),
        })
    }
}

/// The HMP's sensitivity over M_h and the RDM's over M_r along `nominals`, each model from its own
/// history, `ahead` rows further on when given. The RDM runs on a second thread beside the HMP: the
/// two largest costs of a period. An error names the model.
pub fn linearise(
    hmp: &OnlinePredictor,
    rdm: &OnlinePredictor,
    nominals: &Nominals,
    shape: &Shape,
    ahead: Option<&Ahead>,
) -> Result<(Sensitivity, Sensitivity), LinearisationError> {
    let inputs = RolloutInputs::new(hmp, rdm, nominals, shape, ahead)?;
    let (hmp_model, hmp_window, steps_h) = &inputs.hmp;
    let (rdm_model, rdm_window, steps_r) = &inputs.rdm;
    let (sens_h, sens_r) = std::thread::scope(|scope| {
        let rdm_job = scope.spawn(|| {
            sensitivity_window(
                rdm_model,
                rdm_window,
                &inputs.exo_r,
                *steps_r,
                &RDM_CONTROLS,
                &inputs.ranges_r,
            )
        });
        let sens_h = sensitivity_window(
            hmp_model,
            hmp_window,
            &inputs.exo_h,
            *steps_h,
            &HMP_CONTROLS,
            &inputs.ranges_h,
        );
        let sens_r = rdm_job.join().map_err(|_| LinearisationError::Panicked);
        (sens_h, sens_r)
    });
    let sens_h = sens_h.map_err(model_error("HMP"))?;
    let sens_r = sens_r?.map_err(model_error("RDM"))?;
    let skip = inputs.skip;
    Ok((drop_steps(sens_h, skip, 2), drop_steps(sens_r, skip, 3)))
}

/// [`linearise`] with the sensitivities of an earlier linearisation `kept` (the HMP's, the RDM's):
/// only the two nominal rollouts run, along `nominals`, and each is paired with its kept Jacobian —
/// a multi-level real-time iteration, whose sensitivities are refreshed every few periods while the
/// rollouts follow every one. The blocks stand at the same offsets from the period in both, so the
/// Jacobians hold as long as the models respond as they did a few steps before.
pub fn renominalise(
    hmp: &OnlinePredictor,
    rdm: &OnlinePredictor,
    nominals: &Nominals,
    shape: &Shape,
    ahead: Option<&Ahead>,
    kept: (&Sensitivity, &Sensitivity),
) -> Result<(Sensitivity, Sensitivity), LinearisationError> {
    let inputs = RolloutInputs::new(hmp, rdm, nominals, shape, ahead)?;
    let skip = inputs.skip;
    let with_kept = |(model, window, steps): &(&WindowModel, Vec<f32>, usize),
                     exogenous: &[f32],
                     kept: &Sensitivity,
                     outputs: usize,
                     name: &'static str| {
        let rollout =
            rollout_window(model, window, exogenous, *steps).map_err(model_error(name))?;
        let nominal = rollout[skip * outputs..].to_vec();
        if nominal.len() != kept.nominal.len() {
            return Err(LinearisationError::KeptMismatch {
                model: name,
                kept: kept.nominal.len(),
                rollout: nominal.len(),
            });
        }
        Ok(Sensitivity {
            nominal,
            jacobian: kept.jacobian.clone(),
        })
    };
    Ok((
        with_kept(&inputs.hmp, &inputs.exo_h, kept.0, 2, "HMP")?,
        with_kept(&inputs.rdm, &inputs.exo_r, kept.1, 3, "RDM")?,
    ))
}

/// `s` without its first `steps` steps (of `outputs` values each).
fn drop_steps(s: Sensitivity, steps: usize, outputs: usize) -> Sensitivity {
    if steps == 0 || s.nominal.is_empty() {
        return s;
    }
    let cols = s.jacobian.len() / s.nominal.len();
    Sensitivity {
        nominal: s.nominal[steps * outputs..].to_vec(),
        jacobian: s.jacobian[steps * outputs * cols..].to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominals_shift_the_previous_plan_and_raise_weak_pulls_to_the_floor() {
        let forward = |vx: f64| Twist {
            vx,
            ..Twist::default()
        };
        let forces: Vec<Vector2> = (0..10).map(|k| Vector2::new(k as f64, 0.0)).collect();
        let offsets = vec![Vector2::new(1.2, 0.0); 10];
        let commands: Vec<Twist> = (0..5).map(|k| forward(k as f64 / 10.0)).collect();
        let shape = Shape {
            human_steps: 10,
            human_blocks: 3,
            robot_steps: 5,
            robot_blocks: 2,
            force_floor_n: 4.0,
        };
        let now = Now {
            force: Vector2::new(3.0, 0.0),
            offset: Vector2::new(1.0, 0.0),
            command: forward(0.5),
            force_on_robot: Vector2::new(-3.0, 0.0),
        };
        let previous = Previous {
            forces: &forces,
            offsets: &offsets,
            commands: &commands,
        };
        let n = nominals(Some(previous), &now, &shape);
        // Blocks of 9 future rows start at 0, 3, 6: the plan's steps 1, 4, 7; the first below the floor.
        let along_x = |x: f64| Vector2::new(x, 0.0);
        assert_eq!(n.force, vec![along_x(4.0), along_x(4.0), along_x(7.0)]);
        assert_eq!(n.command, vec![forward(0.1), forward(0.3)]);
        // Without a plan, now everywhere (raised to the floor).
        let fresh = nominals(None, &now, &shape);
        assert_eq!(fresh.force, vec![along_x(4.0); 3]);
        assert_eq!(fresh.offset, vec![along_x(1.0); 3]);
    }

    #[test]
    fn dropping_steps_keeps_the_later_rows_of_the_rollout_and_its_jacobian() {
        // 3 steps, 2 outputs, 2 columns.
        let s = Sensitivity {
            nominal: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            jacobian: (0..12).map(|v| v as f32).collect(),
        };
        let d = drop_steps(s, 1, 2);
        assert_eq!(d.nominal, vec![2.0, 3.0, 4.0, 5.0]);
        assert_eq!(d.jacobian, (4..12).map(|v| v as f32).collect::<Vec<_>>());
    }
}
