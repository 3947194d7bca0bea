//! {{name}}: a servoscore controller-tuning plugin, written by `servoscore new-plugin`.
//!
//! Proportional-derivative gains that place both closed-loop poles of each joint's identified
//! mechanics `M(s) = A / (s² + B s + C)` at `−2π · bandwidth_hz`: with `u = kp e + kd ė` the loop
//! is `A / (s² + (B + A kd) s + (C + A kp))`. Replace the rule with yours; keep every method.
//!
//! Thread rules (docs/plugins.md §2): `[any]` may be called from any thread and must be cheap;
//! `[setup]` runs offline (before a performance, or in `servoscore tune`) and may take its time.
//! The engine never calls one instance from two threads at once (hence `Send`).

use serde::Deserialize;
use servoscore_plugin_sdk::guest::TunerPlugin;
use servoscore_plugin_sdk::{
    ConfigKey, Gains, IdentifiedModel, JointGains, PluginError, Tuner, TunerInfo,
};

/// The name a rig's `[tuning] plugin = "{{name}}"` uses.
pub const NAME: &str = "{{name}}";

/// The `[tuning.config]` table of a rig. Unknown keys are refused.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The closed loop's bandwidth, Hz.
    pub bandwidth_hz: f64,
}

impl Default for Config {
    fn default() -> Config {
        Config { bandwidth_hz: 5.0 }
    }
}

/// The tuner.
#[derive(Debug, Clone)]
pub struct {{type}} {
    bandwidth_hz: f64,
}

impl Tuner for {{type}} {
    /// `[any]`, cheap.
    fn describe(&self) -> TunerInfo {
        TunerInfo {
            name: NAME.into(),
            description: format!("PD gains for a {} Hz closed loop", self.bandwidth_hz),
        }
    }

    /// `[setup]`: gains for every joint of the model, or why not. Gains are never negative
    /// (`servoscore plugins check` insists): where the plant alone is already faster than the
    /// target, that gain is 0.
    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        let w = 2.0 * std::f64::consts::PI * self.bandwidth_hz;
        let joints = model
            .joints
            .iter()
            .map(|j| {
                if !(j.a.is_finite() && j.a > 0.0) {
                    return Err(PluginError(format!(
                        "{}: the model's gain A = {} must be positive",
                        j.joint, j.a
                    )));
                }
                Ok(JointGains {
                    joint: j.joint.clone(),
                    kp: ((w * w - j.c) / j.a).max(0.0),
                    ki: 0.0,
                    kd: ((2.0 * w - j.b) / j.a).max(0.0),
                    feedforward_velocity: 0.0,
                    feedforward_acceleration: 0.0,
                    // Unknown: the engine then sends the goals without advancing them.
                    lag_s: 0.0,
                    prefilter: None,
                    design: None,
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Gains { joints })
    }
}

impl TunerPlugin for {{type}} {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    /// `[setup]`: checks the configuration; errors name the key and the value.
    fn new(config: Config) -> Result<Self, PluginError> {
        if !(config.bandwidth_hz > 0.0 && config.bandwidth_hz <= 50.0) {
            return Err(PluginError(format!(
                "configuration: bandwidth_hz = {}: must be more than 0 and at most 50",
                config.bandwidth_hz
            )));
        }
        Ok({{type}} {
            bandwidth_hz: config.bandwidth_hz,
        })
    }

    /// What `servoscore plugins check` prints; it also tries each default against `Config`.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new(
                "bandwidth_hz",
                "number",
                "the closed loop's bandwidth, Hz (more than 0, at most 50)",
            )
            .with_default("5.0"),
        ])
    }
}

// The library's one exported symbol, `servoscore_plugin_entry`: once, in this cdylib crate.
servoscore_plugin_sdk::export_plugin!(tuner: {{type}});
