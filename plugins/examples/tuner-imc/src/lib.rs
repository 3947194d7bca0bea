//! # IMC: an example external servoscore controller-tuning plugin
//!
//! PID gains by internal model control (IMC) from each joint's identified mechanics
//! `M(s) = A / (s² + B s + C)` (torque to angle, what `servoscore identify` fits and the study
//! publishes). IMC inverts the model and follows it with a filter of the model's relative degree,
//! `f(s) = 1 / (λ s + 1)²`, so that the closed loop is `f` itself: critically damped, with the
//! one setting `λ` (the closed loop's time constant) trading speed for robustness. The
//! equivalent feedback controller is
//!
//! ```text
//! K(s) = f / (M (1 − f)) = (s² + B s + C) / (2 A λ s (1 + λ s / 2))
//! ```
//!
//! a PID with a derivative filter of time constant `λ/2`; without the filter,
//!
//! ```text
//! kp = B / (2 A λ),   ki = C / (2 A λ),   kd = 1 / (2 A λ)
//! ```
//!
//! all non-negative for a physical joint (A > 0, B ≥ 0, C ≥ 0). Without the filter the PID
//! cancels the plant's poles exactly: the closed loop's characteristic polynomial is
//! `(s² + B s + C)(s + 1/(2λ))` and the loop itself `1 / (2λ s + 1)`, first order, whose ramp lag
//! `2λ` is the `lag_s` the engine sends goals early by with feedforward on.
//! Joints whose model gives `counts_per_rad` or `controller_period_s` get their gains in those
//! units (per count; `ki` per period, `kd` times one period), as [`JointModel`] documents.
//!
//! ## Configuration (`[tuning.config]`)
//!
//! | key | meaning | default |
//! |---|---|---|
//! | `lambda_s` | the closed loop's time constant λ, s (more than 0, at most 10) | `0.05` |

use serde::Deserialize;
use servoscore_plugin_sdk::guest::TunerPlugin;
use servoscore_plugin_sdk::{
    ConfigKey, Gains, IdentifiedModel, JointGains, JointModel, PluginError, Tuner, TunerInfo,
};

/// The name a rig's `[tuning] plugin = "imc"` uses.
pub const NAME: &str = "imc";

/// λ unless configured, s.
pub const DEFAULT_LAMBDA_S: f64 = 0.05;

/// The largest λ accepted, s: slower than this is no longer a position loop worth the name.
pub const MAX_LAMBDA_S: f64 = 10.0;

/// `[tuning.config]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImcConfig {
    /// The closed loop's time constant, s.
    pub lambda_s: f64,
}

impl Default for ImcConfig {
    fn default() -> ImcConfig {
        ImcConfig {
            lambda_s: DEFAULT_LAMBDA_S,
        }
    }
}

/// The tuner.
#[derive(Debug, Clone, PartialEq)]
pub struct Imc {
    lambda_s: f64,
}

impl Imc {
    /// The gains of one joint, in the joint's controller units.
    pub fn joint_gains(&self, joint: &JointModel) -> Result<JointGains, PluginError> {
        let JointModel { a, b, c, .. } = *joint;
        if !(a.is_finite() && a > 0.0) {
            return Err(PluginError(format!(
                "{}: the model's gain A = {a} must be positive (torque must move the joint)",
                joint.joint
            )));
        }
        for (name, value) in [("B", b), ("C", c)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PluginError(format!(
                    "{}: the model's {name} = {value} must be finite and not negative: IMC needs a \
                     stable, damped model (identify the joint again)",
                    joint.joint
                )));
            }
        }
        let scale = 1.0 / (2.0 * a * self.lambda_s);
        let counts = joint.counts_per_rad.unwrap_or(1.0);
        let period = joint.controller_period_s.unwrap_or(1.0);
        Ok(JointGains {
            joint: joint.joint.clone(),
            kp: b * scale / counts,
            ki: c * scale * period / counts,
            kd: scale / period / counts,
            feedforward_velocity: 0.0,
            feedforward_acceleration: 0.0,
            lag_s: 2.0 * self.lambda_s,
            prefilter: None,
            design: None,
        })
    }
}

impl Tuner for Imc {
    fn describe(&self) -> TunerInfo {
        TunerInfo {
            name: NAME.into(),
            description: format!(
                "IMC PID: the closed loop 1/(λs+1)² with λ = {} s",
                self.lambda_s
            ),
        }
    }

    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        Ok(Gains {
            joints: model
                .joints
                .iter()
                .map(|j| self.joint_gains(j))
                .collect::<Result<_, _>>()?,
        })
    }
}

impl TunerPlugin for Imc {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = ImcConfig;

    fn new(config: ImcConfig) -> Result<Imc, PluginError> {
        if !(config.lambda_s > 0.0 && config.lambda_s <= MAX_LAMBDA_S) {
            return Err(PluginError(format!(
                "configuration: lambda_s = {}: must be more than 0 and at most {MAX_LAMBDA_S} s",
                config.lambda_s
            )));
        }
        Ok(Imc {
            lambda_s: config.lambda_s,
        })
    }

    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new(
                "lambda_s",
                "number",
                "the closed loop's time constant λ, s (more than 0, at most 10)",
            )
            .with_default(format!("{DEFAULT_LAMBDA_S:?}")),
        ])
    }
}

servoscore_plugin_sdk::export_plugin!(tuner: Imc);

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::guest::parse_config;

    fn joint(a: f64, b: f64, c: f64) -> JointModel {
        JointModel {
            joint: "j".into(),
            a,
            b,
            c,
            motor: None,
            limits: None,
            servo_model: None,
            counts_per_rad: None,
            controller_period_s: None,
        }
    }

    fn imc(text: &str) -> Result<Imc, PluginError> {
        Imc::new(parse_config(text)?)
    }

    /// The closed loop's characteristic polynomial, s³ + (B + A kd) s² + (C + A kp) s + A ki, is
    /// the plant's (s² + B s + C) times (s + 1/(2λ)): the plant's poles cancelled, one left.
    #[test]
    fn the_gains_cancel_the_plant_and_leave_one_pole() {
        let (a, b, c) = (0.264, 1.532, 0.897);
        let tuner = imc("lambda_s = 0.1").unwrap();
        let g = tuner.joint_gains(&joint(a, b, c)).unwrap();
        // Characteristic polynomial s³ + (B + A kd) s² + (C + A kp) s + A ki.
        let (p2, p1, p0) = (b + a * g.kd, c + a * g.kp, a * g.ki);
        // It must be (s² + B s + C)(s + 1/(2λ)): the plant's poles cancelled, one pole at −5.
        let r = 1.0 / (2.0 * 0.1);
        for (got, want) in [(p2, b + r), (p1, c + b * r), (p0, c * r)] {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        assert!((g.lag_s - 0.2).abs() < 1e-15);
    }

    #[test]
    fn controller_units_divide_by_counts_and_scale_by_the_period() {
        let tuner = imc("").unwrap();
        let si = tuner.joint_gains(&joint(0.112, 1.985, 1.308)).unwrap();
        let x = tuner
            .joint_gains(&JointModel {
                counts_per_rad: Some(4096.0 / std::f64::consts::TAU),
                controller_period_s: Some(0.001),
                ..joint(0.112, 1.985, 1.308)
            })
            .unwrap();
        let counts = 4096.0 / std::f64::consts::TAU;
        assert!((x.kp - si.kp / counts).abs() < 1e-15);
        assert!((x.ki - si.ki * 0.001 / counts).abs() < 1e-15);
        assert!((x.kd - si.kd / 0.001 / counts).abs() < 1e-12);
    }

    #[test]
    fn bad_models_and_configurations_are_refused_by_name() {
        let tuner = imc("").unwrap();
        let err = tuner.joint_gains(&joint(0.0, 1.0, 1.0)).unwrap_err();
        assert!(err.0.contains("A = 0"), "{err}");
        let err = tuner.joint_gains(&joint(1.0, -1.0, 1.0)).unwrap_err();
        assert!(err.0.contains("B = -1"), "{err}");
        assert_eq!(
            imc("lambda_s = 0").unwrap_err().0,
            "configuration: lambda_s = 0: must be more than 0 and at most 10 s"
        );
        assert!(
            imc("lambda = 1")
                .unwrap_err()
                .0
                .contains("unknown field `lambda`")
        );
    }
}
