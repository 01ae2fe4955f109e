//! The HMP and RDM fed by the bus: the latest person, robot, leash and command in; one input row per
//! model step, and the forecasts out; model reloads. The predictor service and the MPC each run one,
//! fed the same topics; time is passed in (seconds on any monotonic clock) so that tests drive it
//! directly.
//!
//! The inputs arrive at their own rates; each tick samples the latest of each (sample and hold) so the
//! models see rows exactly T apart, as in training. An input older than `input_timeout_s` breaks the
//! row sequence: that task's history is cleared and refilled (a window with a hole in it is not a window
//! the model was trained on).

use std::path::Path;

use bvip_msgs as msgs;

use crate::ModelsConfig;
use crate::contract::{STEP_S, Task};
use crate::features::{self, FeatureError};
use crate::model::PredictError;
use crate::online::{Architecture, OnlinePredictor};
use crate::sidecar::ModelError;

/// A message and when it arrived, s.
#[derive(Debug, Clone)]
struct Latest<M> {
    message: M,
    received_s: f64,
}

fn fresh<M>(latest: &Option<Latest<M>>, now_s: f64, timeout_s: f64) -> Option<&M> {
    latest
        .as_ref()
        .filter(|l| now_s - l.received_s <= timeout_s)
        .map(|l| &l.message)
}

/// What one tick produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Forecasts {
    /// The person's predicted velocities, when the HMP has enough history.
    pub human: Option<msgs::HumanForecast>,
    /// The robot's predicted twists, when the RDM has enough history.
    pub robot: Option<msgs::RobotForecast>,
    /// Oldest sensor stamp behind the forecasts, ns (0 when none).
    pub source_stamp_ns: u64,
}

/// What one sampling step found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sampled {
    /// The HMP got a row and has enough history to predict.
    pub hmp: bool,
    /// The RDM got a row and has enough history to predict.
    pub rdm: bool,
    /// Oldest sensor stamp behind the rows, ns (0 when none).
    pub source_stamp_ns: u64,
}

/// Counters of what the service did, for its status and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Ticks run.
    pub ticks: u64,
    /// Input rows fed to the HMP.
    pub hmp_rows: u64,
    /// Input rows fed to the RDM.
    pub rdm_rows: u64,
    /// Times a task's history was cleared because an input went stale.
    pub gaps: u64,
    /// Messages refused (missing or non-finite fields).
    pub refused: u64,
    /// Successful model reloads.
    pub reloads: u64,
}

/// Both models and the latest inputs they are sampled from.
pub struct Predictors {
    config: ModelsConfig,
    hmp: OnlinePredictor,
    rdm: OnlinePredictor,
    robot: Option<Latest<msgs::RobotState>>,
    human: Option<Latest<msgs::HumanState>>,
    leash: Option<Latest<msgs::LeashState>>,
    command: Option<Latest<msgs::VelocityCommand>>,
    counters: Counters,
}

fn load(dir: &Path, task: Task, arch: Architecture) -> Result<OnlinePredictor, ModelError> {
    let p = OnlinePredictor::load(dir, task, arch)?;
    tracing::info!(
        task = task.name(),
        model = %arch,
        file = %p.path().display(),
        version = p.version(),
        history_steps = p.needed(),
        "model loaded"
    );
    Ok(p)
}

impl Predictors {
    /// Loads both models named by `config`.
    pub fn new(config: ModelsConfig) -> Result<Self, ModelError> {
        let hmp = load(&config.dir, Task::Hmp, config.hmp)?;
        let rdm = load(&config.dir, Task::Rdm, config.rdm)?;
        Ok(Self {
            config,
            hmp,
            rdm,
            robot: None,
            human: None,
            leash: None,
            command: None,
            counters: Counters::default(),
        })
    }

    /// The HMP in use.
    pub fn hmp(&self) -> &OnlinePredictor {
        &self.hmp
    }

    /// The RDM in use.
    pub fn rdm(&self) -> &OnlinePredictor {
        &self.rdm
    }

    /// What the service did so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    fn keep<M>(
        &mut self,
        checked: Result<(), FeatureError>,
        message: &M,
        now_s: f64,
    ) -> Result<Option<Latest<M>>, FeatureError>
    where
        M: Clone,
    {
        match checked {
            Ok(()) => Ok(Some(Latest {
                message: message.clone(),
                received_s: now_s,
            })),
            Err(e) => {
                self.counters.refused += 1;
                Err(e)
            }
        }
    }

    /// The localized robot (`state/robot`); refused, and the previous one kept, when a field is bad.
    pub fn on_robot(&mut self, m: &msgs::RobotState, now_s: f64) -> Result<(), FeatureError> {
        self.robot = self.keep(features::check_robot(m), m, now_s)?;
        Ok(())
    }

    /// The located person (`state/human`).
    pub fn on_human(&mut self, m: &msgs::HumanState, now_s: f64) -> Result<(), FeatureError> {
        self.human = self.keep(features::check_human(m), m, now_s)?;
        Ok(())
    }

    /// The leash (`state/leash`).
    pub fn on_leash(&mut self, m: &msgs::LeashState, now_s: f64) -> Result<(), FeatureError> {
        self.leash = self.keep(features::check_leash(m), m, now_s)?;
        Ok(())
    }

    /// The robot's velocity command (`cmd/velocity`).
    pub fn on_command(
        &mut self,
        m: &msgs::VelocityCommand,
        now_s: f64,
    ) -> Result<(), FeatureError> {
        self.command = self.keep(features::check_command(m), m, now_s)?;
        Ok(())
    }

    /// The twist the robot is executing: the latest command while it is valid, else zero (the gateway
    /// stops the robot when commands time out).
    fn executing(&self, now_s: f64) -> msgs::Twist2D {
        self.command
            .as_ref()
            .filter(|c| {
                let valid = if c.message.valid_for_s > 0.0 {
                    c.message.valid_for_s
                } else {
                    self.config.input_timeout_s
                };
                now_s - c.received_s <= valid
            })
            .and_then(|c| c.message.twist)
            .unwrap_or_default()
    }

    /// One model step: samples the latest inputs into a row per task (or clears a task's history when
    /// an input is stale). Returns which models are ready to predict.
    pub fn sample(&mut self, now_s: f64) -> Result<Sampled, PredictError> {
        self.counters.ticks += 1;
        let timeout = self.config.input_timeout_s;
        let robot = fresh(&self.robot, now_s, timeout).cloned();
        let human = fresh(&self.human, now_s, timeout).cloned();
        let leash = fresh(&self.leash, now_s, timeout).cloned();
        let command = self.executing(now_s);
        let mut out = Sampled::default();
        let mut sources = Vec::new();
        match (&human, &robot, &leash) {
            (Some(h), Some(r), Some(l)) => {
                self.hmp.push(&features::hmp_row(h, r, l))?;
                self.counters.hmp_rows += 1;
                out.hmp = self.hmp.ready();
                sources.extend([h.header.as_ref(), r.header.as_ref(), l.header.as_ref()]);
            }
            _ => self.gap(Task::Hmp)?,
        }
        match (&robot, &leash) {
            (Some(r), Some(l)) => {
                self.rdm.push(&features::rdm_row(r, &command, l))?;
                self.counters.rdm_rows += 1;
                out.rdm = self.rdm.ready();
                sources.extend([r.header.as_ref(), l.header.as_ref()]);
            }
            _ => self.gap(Task::Rdm)?,
        }
        out.source_stamp_ns = sources
            .into_iter()
            .flatten()
            .map(msgs::source_stamp_ns)
            .filter(|&s| s > 0)
            .min()
            .unwrap_or(0);
        Ok(out)
    }

    /// One model step: [`Predictors::sample`], then the forecasts over `steps` steps: the person's
    /// under the guiding pull `guide_tension_n` along the leash now (0: the pull felt now, held), the
    /// robot's with the command held.
    pub fn tick(
        &mut self,
        now_s: f64,
        steps: usize,
        guide_tension_n: f64,
    ) -> Result<Forecasts, PredictError> {
        let sampled = self.sample(now_s)?;
        let mut out = Forecasts {
            source_stamp_ns: sampled.source_stamp_ns,
            ..Default::default()
        };
        if sampled.hmp {
            let felt = self
                .hmp
                .last_exogenous()
                .ok_or_else(|| PredictError::Run("the HMP has no row".into()))?;
            let guided = guided_force(&felt, guide_tension_n);
            out.human = Some(human_forecast(
                &self.hmp,
                &self.hmp.rollout_under(&guided, steps)?,
            ));
        }
        if sampled.rdm {
            out.robot = Some(robot_forecast(&self.rdm, &self.rdm.rollout_held(steps)?));
        }
        Ok(out)
    }

    /// The latest robot state, when fresh at `now_s`.
    pub fn robot(&self, now_s: f64) -> Option<&msgs::RobotState> {
        fresh(&self.robot, now_s, self.config.input_timeout_s)
    }

    /// The latest person state, when fresh at `now_s`.
    pub fn human(&self, now_s: f64) -> Option<&msgs::HumanState> {
        fresh(&self.human, now_s, self.config.input_timeout_s)
    }

    /// The latest leash state, when fresh at `now_s`.
    pub fn leash(&self, now_s: f64) -> Option<&msgs::LeashState> {
        fresh(&self.leash, now_s, self.config.input_timeout_s)
    }

    /// The command being executed at `now_s` (zero when none is valid).
    pub fn command(&self, now_s: f64) -> msgs::Twist2D {
        self.executing(now_s)
    }

    fn gap(&mut self, task: Task) -> Result<(), PredictError> {
        let p = match task {
            Task::Hmp => &mut self.hmp,
            Task::Rdm => &mut self.rdm,
        };
        if p.rows() > 0 {
            tracing::warn!(task = task.name(), "an input went stale: history cleared");
            self.counters.gaps += 1;
            p.reset()?;
        }
        Ok(())
    }

    /// Reloads the models from disk (another architecture where the request names one), each warmed
    /// from the history so far. All or nothing: on any error both models stay as they were.
    pub fn reload(&mut self, request: &msgs::ReloadModelsRequest) -> msgs::ReloadModelsResponse {
        match self.try_reload(request) {
            Ok(()) => {
                self.counters.reloads += 1;
                self.describe(String::new())
            }
            Err(e) => self.describe(e),
        }
    }

    fn try_reload(&mut self, request: &msgs::ReloadModelsRequest) -> Result<(), String> {
        let pick =
            |name: &str, current: Architecture, task: Task| -> Result<Architecture, String> {
                if name.is_empty() {
                    return Ok(current);
                }
                match Architecture::parse(name) {
                    Some(a) if a.serves(task) => Ok(a),
                    _ => Err(format!(
                        "{}_model = {name:?}: not a model of the {} (one of {})",
                        task.name(),
                        task.name(),
                        Architecture::ALL
                            .iter()
                            .filter(|a| a.serves(task))
                            .map(|a| a.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )),
                }
            };
        let hmp_arch = pick(&request.hmp_model, self.hmp.architecture(), Task::Hmp)?;
        let rdm_arch = pick(&request.rdm_model, self.rdm.architecture(), Task::Rdm)?;
        let dir = self.config.dir.clone();
        let hmp = self
            .hmp
            .reloaded(&dir, hmp_arch)
            .map_err(|e| e.to_string())?;
        let rdm = self
            .rdm
            .reloaded(&dir, rdm_arch)
            .map_err(|e| e.to_string())?;
        tracing::info!(
            hmp = %hmp_arch, hmp_version = hmp.version(),
            rdm = %rdm_arch, rdm_version = rdm.version(),
            "models reloaded"
        );
        self.hmp = hmp;
        self.rdm = rdm;
        self.config.hmp = hmp_arch;
        self.config.rdm = rdm_arch;
        Ok(())
    }

    fn describe(&self, error: String) -> msgs::ReloadModelsResponse {
        msgs::ReloadModelsResponse {
            header: None,
            hmp_model: self.hmp.architecture().name().into(),
            hmp_version: self.hmp.version().into(),
            rdm_model: self.rdm.architecture().name().into(),
            rdm_version: self.rdm.version().into(),
            error,
        }
    }
}

/// The HMP's force channels (`force_hx`, `force_hy`, N) set to `guide_n` along the force felt now;
/// the felt force as it is when `guide_n` is 0 or the leash pulls nowhere (slack).
fn guided_force(felt: &[f32], guide_n: f64) -> Vec<f32> {
    let magnitude = f64::from(felt[0]).hypot(f64::from(felt[1]));
    if guide_n <= 0.0 || magnitude < 1e-3 {
        return felt.to_vec();
    }
    let scale = guide_n / magnitude;
    felt.iter()
        .map(|f| (f64::from(*f) * scale) as f32)
        .collect()
}

fn human_forecast(p: &OnlinePredictor, v: &[f32]) -> msgs::HumanForecast {
    msgs::HumanForecast {
        header: None,
        velocities: v
            .chunks(2)
            .map(|c| msgs::Vec2 {
                x: f64::from(c[0]),
                y: f64::from(c[1]),
            })
            .collect(),
        step_s: STEP_S,
        model: p.architecture().name().into(),
        model_version: p.version().into(),
    }
}

fn robot_forecast(p: &OnlinePredictor, v: &[f32]) -> msgs::RobotForecast {
    msgs::RobotForecast {
        header: None,
        twists: v
            .chunks(3)
            .map(|c| msgs::Twist2D {
                vx: f64::from(c[0]),
                vy: f64::from(c[1]),
                wz: f64::from(c[2]),
            })
            .collect(),
        step_s: STEP_S,
        model: p.architecture().name().into(),
        model_version: p.version().into(),
    }
}

#[cfg(test)]
mod tests {
    use super::guided_force;

    #[test]
    fn the_guided_force_keeps_the_direction_felt_and_takes_the_guide_strength() {
        let g = guided_force(&[3.0, -4.0], 10.0);
        assert!(
            (g[0] - 6.0).abs() < 1e-5 && (g[1] + 8.0).abs() < 1e-5,
            "{g:?}"
        );
        assert_eq!(guided_force(&[3.0, -4.0], 0.0), vec![3.0, -4.0]);
        assert_eq!(guided_force(&[0.0, 0.0], 5.0), vec![0.0, 0.0]);
    }
}
