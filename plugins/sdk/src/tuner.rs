//! The controller-tuning plugin kind: PID gains from an identified joint model.
//!
//! Tuning runs offline (`servoscore tune`), so its data crosses the ABI as JSON of these types.
//! Thread rule for every method: `[setup]`, one call at a time per instance.

use serde::{Deserialize, Serialize};

/// The electrical and gear parameters of a joint's DC motor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Torque constant, N·m/A (at the output, after the gear).
    pub kt: f64,
    /// Back-EMF constant, V·s/rad (at the output).
    pub kv: f64,
    /// Winding resistance, Ω.
    pub resistance: f64,
    /// Winding inductance, H.
    pub inductance: f64,
    /// Gear ratio (motor turns per output turn).
    pub gear_ratio: f64,
}

/// What the actuator can deliver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorLimits {
    /// Supply voltage, V.
    pub supply_voltage: f64,
    /// The largest PWM command (X-series: 885 of 885 = 100 %).
    pub pwm_limit: f64,
    /// Current limit, A.
    pub current_limit: f64,
}

/// One joint's identified mechanics M(s) = A / (s² + B s + C), from torque to angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointModel {
    pub joint: String,
    pub a: f64,
    pub b: f64,
    pub c: f64,
    #[serde(default)]
    pub motor: Option<MotorParams>,
    #[serde(default)]
    pub limits: Option<ActuatorLimits>,
    /// The servo model (e.g. `XM430-W350`), for tuners that know factory settings.
    #[serde(default)]
    pub servo_model: Option<String>,
    /// Position counts per radian that the hardware's controller measures its error in
    /// (Dynamixel X: 4096 / 2π ≈ 651.9, as in the `sim` plugin). Absent: the error is in
    /// radians. A tuner then divides its gains by this factor: gains per count.
    #[serde(default)]
    pub counts_per_rad: Option<f64>,
    /// The time unit of the hardware controller's integral and derivative gains, s: its
    /// integral term is `ki · Σ e` (the error summed once per period, `∫e dt / T`) and its
    /// derivative term `kd · Δe` (the change of the error over one period, `T · de/dt`).
    /// Dynamixel X, and the `sim` plugin: 0.001 (the firmware's 1 ms cycle). Absent: 1 s,
    /// i.e. `ki` in 1/s and `kd` in s (continuous-time SI), so that ki = Ki·T, kd = Kd/T.
    #[serde(default)]
    pub controller_period_s: Option<f64>,
}

/// Every joint's model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifiedModel {
    pub joints: Vec<JointModel>,
}

/// PID (and feedforward) gains of one joint, in the hardware controller's units (error in
/// counts, time in its period T, see [`JointModel::controller_period_s`]); the hardware plugin
/// converts them to its registers (Dynamixel X: raw = value × 128, × 65536, × 16 for P, I, D
/// and × 4 for both feedforward gains).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointGains {
    pub joint: String,
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Output per unit of the goal's velocity, counts per T (the X series' Feedforward 1st
    /// Gain / 4).
    #[serde(default)]
    pub feedforward_velocity: f64,
    /// Output per unit of the goal's acceleration, counts per T² (Feedforward 2nd Gain / 4).
    #[serde(default)]
    pub feedforward_acceleration: f64,
    /// How far the tuned loop lags behind a moving goal, s (its ramp lag: the s¹ coefficient of
    /// the error's transfer function e/r, from the model the gains were tuned on). With
    /// feedforward on, the engine sends this joint's goals that much early so that it arrives
    /// on time. 0: unknown (factory gains), nothing is advanced.
    #[serde(default)]
    pub lag_s: f64,
}

/// Gains for every joint.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub joints: Vec<JointGains>,
}

/// What a tuner says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TunerInfo {
    pub name: String,
    pub description: String,
}

/// A controller-tuning plugin.
pub trait Tuner: Send {
    /// `[any]`
    fn describe(&self) -> TunerInfo;
    /// Gains for every joint of `model`, or why not. `[setup]`
    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, crate::PluginError>;
}
