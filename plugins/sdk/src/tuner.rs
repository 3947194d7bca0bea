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

/// The X series' register scales: register = controller gain × scale (Position P, I, D Gain;
/// Feedforward 1st and 2nd Gain). The firmware's gains are KPP = P/128, KPI = I/65536,
/// KPD = D/16 and K_FF = value/4.
pub mod x_series {
    pub const P_SCALE: f64 = 128.0;
    pub const I_SCALE: f64 = 65536.0;
    pub const D_SCALE: f64 = 16.0;
    pub const FF_SCALE: f64 = 4.0;
    /// The largest value of a gain register.
    pub const REGISTER_MAX: f64 = 16383.0;
}

/// One joint's gains as the X series' registers hold them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct XSeriesGains {
    pub p: u16,
    pub i: u16,
    pub d: u16,
    /// Feedforward 1st Gain (velocity).
    pub ff1: u16,
    /// Feedforward 2nd Gain (acceleration).
    pub ff2: u16,
}

impl JointGains {
    /// The registers of an X-series servo for these gains: each gain × its scale, rounded and
    /// held within 0–16383, as the servo itself would hold a larger value. One conversion for
    /// every plugin that speaks to (or simulates) these servos.
    pub fn x_series(&self) -> XSeriesGains {
        use x_series::*;
        let raw = |value: f64, scale: f64| (value * scale).round().clamp(0.0, REGISTER_MAX) as u16;
        XSeriesGains {
            p: raw(self.kp, P_SCALE),
            i: raw(self.ki, I_SCALE),
            d: raw(self.kd, D_SCALE),
            ff1: raw(self.feedforward_velocity, FF_SCALE),
            ff2: raw(self.feedforward_acceleration, FF_SCALE),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn x_series_registers_are_the_gains_times_their_scales_held_inside_16383() {
        let g = JointGains {
            joint: "j".into(),
            kp: 6.25,
            ki: 0.0267145,
            kd: 371.348,
            feedforward_velocity: 432.2,
            feedforward_acceleration: 5000.0,
            lag_s: 0.0,
        };
        assert_eq!(
            g.x_series(),
            XSeriesGains {
                p: 800,
                i: 1751,
                d: 5942,
                ff1: 1729,
                ff2: 16383
            }
        );
        let negative = JointGains { kp: -1.0, ..g };
        assert_eq!(negative.x_series().p, 0);
    }
}
