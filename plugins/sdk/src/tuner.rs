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
    /// Gear ratio (motor turns per output turn), where known: kt and kv are at the output
    /// already, so no tuner needs it to tune.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gear_ratio: Option<f64>,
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
    /// The reference prefilter the engine applies to this joint's goals before they are sent
    /// (its trajectory stage), so that hardware applying kp, ki, kd to the error realises a
    /// two-degree-of-freedom law exactly: PI-D and I-PD are PID on the error with the
    /// reference filtered by F(s) = (Kp s + Ki)/(Kd s² + Kp s + Ki), resp. Ki/(Kd s² + Kp s + Ki).
    /// Absent: the goals go as planned (1-DOF PID).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefilter: Option<Prefilter>,
    /// How the tuner designed these gains, for the people who read the gains file and the
    /// checks that hold a design to what it says. Absent: the tuner does not say.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design: Option<GainsDesign>,
}

/// A reference prefilter F(s) = numerator(s) / denominator(s): coefficients in ascending
/// powers of s (s in 1/seconds, i.e. continuous time), both starting with 1 so that F(0) = 1
/// (a goal held still is reached exactly), the numerator's degree at most the denominator's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prefilter {
    pub numerator: Vec<f64>,
    pub denominator: Vec<f64>,
}

impl Prefilter {
    /// The filter's order: its denominator's degree.
    pub fn order(&self) -> usize {
        degree(&self.denominator)
    }

    /// Why the filter cannot be applied (not F(0) = 1, improper, not a number), or `None`.
    pub fn problem(&self) -> Option<String> {
        let (n, d) = (&self.numerator, &self.denominator);
        if n.iter().chain(d).any(|v| !v.is_finite()) {
            return Some("a coefficient is not a number".into());
        }
        let one = |p: &[f64]| p.first().is_some_and(|v| (v - 1.0).abs() <= 1e-12);
        if !(one(n) && one(d)) {
            return Some("numerator and denominator must both start with 1 (F(0) = 1)".into());
        }
        if degree(n) > self.order() {
            return Some("the numerator's degree is above the denominator's (improper)".into());
        }
        None
    }
}

/// A polynomial's degree (coefficients ascending; trailing zeros do not count).
fn degree(p: &[f64]) -> usize {
    p.iter().rposition(|v| *v != 0.0).unwrap_or(0)
}

/// How a joint's gains were designed (model matching).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsDesign {
    /// The control law, e.g. "i-pd: u = (Ki/s)(r − y) − (Kp + Kd s) y".
    pub structure: String,
    /// The reference model's ωm, rad/s.
    pub wm_rad_s: f64,
    /// What bound ωm where the tuner chose it (`wm = "auto"`): the check the next faster ωm
    /// fails (negative gain, stability, PWM, sampling, gain register) or the search range's
    /// end. Absent: ωm was given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wm_bound: Option<String>,
    /// The reference model's moments δ1..δ3 of 1/G_m(s) = 1 + δ1 s + δ2 s² + δ3 s³, s, s², s³.
    pub reference_moments: [f64; 3],
    /// The tuned loop's c1..c3 of 1/G_yr(s) = 1 + c1 s + c2 s² + c3 s³ + … (feedback and
    /// prefilter, without feedforward): equal to `reference_moments` where the matching is
    /// exact.
    pub loop_moments: [f64; 3],
    /// Set where Ki was raised to Kp / this (s) by an explicit longest integral time, which
    /// gives up the exact matching.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral_floor_s: Option<f64>,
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
            prefilter: None,
            design: None,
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

#[cfg(test)]
mod prefilter_tests {
    use super::Prefilter;

    #[test]
    fn a_prefilter_must_pass_a_held_goal_and_be_proper() {
        let good = Prefilter {
            numerator: vec![1.0],
            denominator: vec![1.0, 0.1, 0.002],
        };
        assert_eq!(good.problem(), None);
        let offset = Prefilter {
            numerator: vec![2.0],
            ..good.clone()
        };
        assert!(offset.problem().unwrap().contains("F(0) = 1"));
        let improper = Prefilter {
            numerator: vec![1.0, 0.0, 0.0, 1.0],
            ..good.clone()
        };
        assert!(improper.problem().unwrap().contains("improper"));
        let nan = Prefilter {
            numerator: vec![1.0, f64::NAN],
            ..good
        };
        assert!(nan.problem().unwrap().contains("not a number"));
    }
}
