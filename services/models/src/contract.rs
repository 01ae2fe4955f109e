//! What the predictor expects of a model: the tasks' feature order and units, the step, the frame, the
//! opset. It mirrors `onnx/bvip_models/spec.py`; the test that loads every committed model against it
//! keeps the two in step.

/// ONNX opset of the exported models.
pub const OPSET: u32 = 17;
/// Sidecar format version understood here.
pub const SIDECAR_FORMAT: u32 = 1;

/// A channel: name and unit.
pub type Channel = (&'static str, &'static str);

/// A prediction task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// Human Motion Predictor: the person's next velocity from past velocities and tensions.
    Hmp,
    /// Robot Dynamics Model: the robot's next velocity from past velocities, commands and forces.
    Rdm,
}

impl Task {
    /// `hmp` or `rdm`, as sidecars name it.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hmp => "hmp",
            Task::Rdm => "rdm",
        }
    }

    /// Input channels in order.
    pub fn inputs(self) -> &'static [Channel] {
        match self {
            Task::Hmp => &[
                ("human_vx", "m/s"),
                ("human_vy", "m/s"),
                ("force_hx", "N"),
                ("force_hy", "N"),
            ],
            Task::Rdm => &[
                ("robot_vx", "m/s"),
                ("robot_vy", "m/s"),
                ("robot_wz", "rad/s"),
                ("cmd_vx", "m/s"),
                ("cmd_vy", "m/s"),
                ("cmd_wz", "rad/s"),
                ("force_rx", "N"),
                ("force_ry", "N"),
            ],
        }
    }

    /// Output channels in order: the next velocity.
    pub fn outputs(self) -> &'static [Channel] {
        match self {
            Task::Hmp => &[("human_vx", "m/s"), ("human_vy", "m/s")],
            Task::Rdm => &[
                ("robot_vx", "m/s"),
                ("robot_vy", "m/s"),
                ("robot_wz", "rad/s"),
            ],
        }
    }

    /// The frame of the planar quantities: `map` (HMP) or `body` (RDM).
    pub fn frame(self) -> &'static str {
        match self {
            Task::Hmp => "map",
            Task::Rdm => "body",
        }
    }

    /// For each input channel, the output channel it is the previous value of (the fed-back state),
    /// or `None` for an exogenous input (tension, command) that a rollout must be given.
    pub fn feedback(self) -> Vec<Option<usize>> {
        self.inputs()
            .iter()
            .map(|(name, _)| self.outputs().iter().position(|(o, _)| o == name))
            .collect()
    }
}

/// The model's sampling period, s (the datasets' and the planners' 50 Hz).
pub const STEP_S: f64 = bvip_msgs::defaults::PLANNING_STEP_S;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feedback_maps_state_inputs_to_outputs() {
        assert_eq!(Task::Hmp.feedback(), vec![Some(0), Some(1), None, None]);
        assert_eq!(
            Task::Rdm.feedback(),
            vec![Some(0), Some(1), Some(2), None, None, None, None, None]
        );
    }
}
