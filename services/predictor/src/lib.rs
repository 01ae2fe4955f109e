//! The predictor service's settings; the models themselves are [`bvip_models`], which the MPC runs too.
//! `main.rs` wires [`bvip_models::Predictors`] to the bus: the person's and the robot's forecasts every
//! step T, for the planner's waypoint selector and for tools.

use bvip_models::{InvalidSetting, ModelsConfig};
use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "predictor";

/// The `[predictor]` table of the service's configuration file (`BVIP_PREDICTOR__*` in the environment),
/// with `[predictor.models]` for the models. Unknown keys are refused, so a misspelt setting is an error
/// rather than silently ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The HMP and RDM whose forecasts are published.
    pub models: ModelsConfig,
    /// Steps of each forecast (at the models' step T).
    pub horizon_steps: usize,
    /// The pull the person's forecast assumes, N, along the leash's direction now: the guiding pull, so
    /// that the forecast is the pace they walk when guided (their own), whatever they feel now. 0 holds
    /// the pull felt now instead.
    pub guide_tension_n: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            // The models the MPC controls with (the CNN for both tasks), so that the forecasts on the
            // bus are the control's. The TCN scored best one step ahead on the simulated held-out
            // people (onnx/results/hmp.md) and the predictor can stream it (`hmp = "tcn"`), but the MPC
            // cannot linearise it within its period.
            models: ModelsConfig::default(),
            horizon_steps: bvip_msgs::defaults::HORIZON_STEPS,
            guide_tension_n: bvip_msgs::defaults::GUIDE_TENSION_N,
        }
    }
}

impl Config {
    /// Refuses settings no predictor can use, naming the key.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        self.models.validate(SERVICE)?;
        if self.horizon_steps == 0 {
            return Err(InvalidSetting::new(
                "predictor.horizon_steps",
                0,
                "must be at least 1",
            ));
        }
        if !(self.guide_tension_n.is_finite() && self.guide_tension_n >= 0.0) {
            return Err(InvalidSetting::new(
                "predictor.guide_tension_n",
                self.guide_tension_n,
                "must be a pull of at least 0 N",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_models::Architecture;

    #[test]
    fn the_defaults_are_valid_and_bad_settings_are_named() {
        Config::default().validate().unwrap();
        let e = Config {
            horizon_steps: 0,
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "predictor.horizon_steps");
        let mut c = Config::default();
        c.models.rdm = Architecture::Geoc;
        assert_eq!(c.validate().unwrap_err().key, "predictor.models.rdm");
        c = Config::default();
        c.models.input_timeout_s = f64::NAN;
        assert_eq!(
            c.validate().unwrap_err().key,
            "predictor.models.input_timeout_s"
        );
    }
}
