//! A test tuner with a sign error: proportional gains `C/A + 1` and derivative gains `1 − B/A`
//! per joint, which is negative for a joint whose damping B exceeds its gain A (as do several
//! of the study's joints). A negative gain destabilises the loop, so `servoscore plugins check`
//! must name the joint and the gain.

use serde::Deserialize;
use servoscore_plugin_sdk::guest::TunerPlugin;
use servoscore_plugin_sdk::{Gains, IdentifiedModel, JointGains, PluginError, Tuner, TunerInfo};

/// The tuner.
#[derive(Debug)]
pub struct NegativeGains;

/// No keys.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoConfig {}

impl Tuner for NegativeGains {
    fn describe(&self) -> TunerInfo {
        TunerInfo {
            name: "negative-gains".into(),
            description: "a test tuner whose derivative gain can be negative".into(),
        }
    }

    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        Ok(Gains {
            joints: model
                .joints
                .iter()
                .map(|j| JointGains {
                    joint: j.joint.clone(),
                    kp: j.c / j.a + 1.0,
                    ki: 0.0,
                    kd: 1.0 - j.b / j.a,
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

impl TunerPlugin for NegativeGains {
    const NAME: &'static str = "negative-gains";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = NoConfig;

    fn new(_config: NoConfig) -> Result<Self, PluginError> {
        Ok(NegativeGains)
    }
}

servoscore_plugin_sdk::export_plugin!(tuner: NegativeGains);
