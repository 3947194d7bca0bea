//! The `default` controller-tuning plugin: every joint gets the servo's factory position gains.
//!
//! ROBOTIS X-series servos (XM430-W350, XM540-W270, XM540-W150) ship with Position P Gain 800,
//! I 0, D 0 and no feedforward (control table addresses 80–90); the firmware's controller gain
//! is the register value / 128 for P, / 65536 for I, / 16 for D. This tuner ignores the model:
//! it is the baseline the model-based tuners are measured against (the study's "factory gains"
//! run). The gains it returns are controller gains, not register values; the hardware plugin
//! converts them.

use serde::Deserialize;
use servoscore_plugin_sdk::guest::TunerPlugin;
use servoscore_plugin_sdk::{Gains, IdentifiedModel, JointGains, PluginError, Tuner, TunerInfo};

/// The factory Position P Gain register value of the X series.
pub const FACTORY_P_REGISTER: f64 = 800.0;

/// The firmware's scale of the Position P Gain register.
pub const P_REGISTER_SCALE: f64 = 128.0;

/// Configuration: optional overrides of the register values, for servos set up differently.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Position P Gain register value (default 800).
    pub p_register: Option<f64>,
}

/// The factory-gains tuner.
#[derive(Debug, Clone)]
pub struct FactoryGains {
    p_register: f64,
}

impl Tuner for FactoryGains {
    fn describe(&self) -> TunerInfo {
        TunerInfo {
            name: "default".into(),
            description: format!(
                "the servo's factory position gains (P register {}, I 0, D 0): the baseline without a model",
                self.p_register
            ),
        }
    }

    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        Ok(Gains {
            joints: model
                .joints
                .iter()
                .map(|j| JointGains {
                    joint: j.joint.clone(),
                    kp: self.p_register / P_REGISTER_SCALE,
                    ki: 0.0,
                    kd: 0.0,
                    feedforward_velocity: 0.0,
                    feedforward_acceleration: 0.0,
                    lag_s: 0.0,
                    prefilter: None,
                    design: None,
                })
                .collect(),
        })
    }
}

impl TunerPlugin for FactoryGains {
    const NAME: &'static str = "default";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    fn new(config: Config) -> Result<Self, PluginError> {
        let p_register = config.p_register.unwrap_or(FACTORY_P_REGISTER);
        if !(0.0..=16383.0).contains(&p_register) {
            return Err(PluginError(format!(
                "p_register = {p_register} is outside the register's range 0–16383"
            )));
        }
        Ok(FactoryGains { p_register })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::JointModel;
    use servoscore_plugin_sdk::guest::parse_config;

    #[test]
    fn factory_gains_for_every_joint() {
        let tuner = FactoryGains::new(Config::default()).unwrap();
        let model = IdentifiedModel {
            joints: ["l_arm_joint1", "l_arm_joint2"]
                .iter()
                .map(|j| JointModel {
                    joint: j.to_string(),
                    a: 0.112,
                    b: 1.985,
                    c: 0.0,
                    motor: None,
                    limits: None,
                    servo_model: None,
                    counts_per_rad: None,
                    controller_period_s: None,
                })
                .collect(),
        };
        let gains = tuner.compute_gains(&model).unwrap();
        assert_eq!(gains.joints.len(), 2);
        assert_eq!(gains.joints[1].kp, 6.25);
        assert_eq!(gains.joints[1].ki, 0.0);
    }

    #[test]
    fn config_is_checked() {
        assert!(parse_config::<Config>("p_register = 640").is_ok());
        let err = parse_config::<Config>("p_gain = 640").unwrap_err();
        assert!(err.0.contains("unknown field `p_gain`"), "{err}");
        let cfg = parse_config::<Config>("p_register = 99999").unwrap();
        assert!(FactoryGains::new(cfg).is_err());
    }
}
