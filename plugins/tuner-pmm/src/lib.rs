//! # The `pmm` controller-tuning plugin: partial model matching (Kitamori)
//!
//! Each joint's PID gains are chosen so that the closed loop y/r matches a third-order
//! reference model in its first moments. With the Maclaurin series of the inverse plant
//! 1/P(s) = h0 + h1 s + h2 s² + h3 s³ + … and the reference
//! 1/G_m3(s) = 1 + δ1 s + δ2 s² + δ3 s³, δ = (α1/ωm, α2/ωm², 1/ωm³), the coefficients of
//! s¹, s², s³ of 1/G_yr are set to δ1, δ2, δ3 (C1 = Kp + Ki/s + Kd s):
//!
//! | structure | law | 1/G_yr | gains |
//! |---|---|---|---|
//! | `pid` | u = C1 (r − y) | 1 + s h /(Ki + Kp s + Kd s²) | Ki = h0/δ1; Kp = (h1 − Ki δ2)/δ1; Kd = (h2 − Ki δ3 − Kp δ2)/δ1 |
//! | `pi-d` | u = (Kp + Ki/s)(r − y) − Kd s y | (s h + Ki + Kp s + Kd s²)/(Ki + Kp s) | Ki = h0/δ1; Kp = (h2 − Ki δ3)/δ2; Kd = Ki δ2 + Kp δ1 − h1 |
//! | `i-pd` | u = (Ki/s)(r − y) − (Kp + Kd s) y | 1 + ((h0 + Kp) s + (h1 + Kd) s² + h2 s³ + …)/Ki | Ki = h2/δ3; Kp = δ1 Ki − h0; Kd = δ2 Ki − h1 |
//!
//! (PI-D: writing 1/G_yr − 1 = s·(h + Kd s)/(Ki + Kp s) = δ1 s + δ2 s² + δ3 s³ + … and
//! multiplying out, s⁰: h0 = δ1 Ki; s¹: h1 + Kd = δ1 Kp + δ2 Ki; s²: h2 = δ2 Kp + δ3 Ki.)
//! All three share the characteristic polynomial s·den(s) + num(s)·(Kd s² + Kp s + Ki) of
//! P = num/den; they differ in their zeros. For a second-order plant, I-PD is exact model
//! matching: the loop is G_m3 itself. PID and PI-D match only these moments: their loops keep
//! a slow real pole next to the controller's zero (of Kd s² + Kp s + Ki, or Kp s + Ki), so the
//! step response has a long tail, and 1-DOF PID overshoots the reference by up to ~18 % of
//! the step at the ωm `auto` picks for the study's joints (PI-D ~10 %).
//!
//! ## Plant and units
//! See [`Plant::from_model`]: M(s) = A/(s² + B s + C) (torque → angle); with the motor the
//! input is the voltage, θ/V = Kt M/((L s + R) + Kt Kv s M), so
//! 1/P = [(L s + R)(s² + B s + C)/A + Kt Kv s]/Kt (the gear ratio is not used: kt and kv are
//! at the output). With `limits` the controller's output is in PWM units,
//! V = u · supply_voltage/pwm_limit; with `counts_per_rad` its error is in counts. Then
//! 1/P_controller = 1/P · pwm_limit/(supply_voltage · counts_per_rad), and every gain is
//! scaled by the same factor (the matching equations are linear in h).
//!
//! The continuous gains Kp [u/y], Ki [u/(y·s)], Kd [u·s/y] are returned in the hardware's time
//! unit T = `controller_period_s` (default 1 s): kp = Kp, ki = Ki·T, kd = Kd/T. The `sim`
//! plugin's servo computes `PWM = KPP·e + KPI·1000·∫e dt + KPD·0.001·de/dt` (e in pulses,
//! t in s, KPP = P/128 = kp, KPI = I/65536 = ki, KPD = D/16 = kd): T = 0.001 s, so a model for
//! the `sim` (or a Dynamixel X) carries `counts_per_rad = 4096/2π`, `limits` (12 V, 885) and
//! `controller_period_s = 0.001`. Its registers hold at most 16383, i.e. kp ≤ 127.99,
//! ki ≤ 0.24998, kd ≤ 1023.9 ([`DYNAMIXEL_X_GAIN_LIMITS`]), and the servo silently clamps
//! larger values: set `gain_limits = "dynamixel-x"` to have `auto` respect them (for the paper
//! preset's joints the PWM-limited `auto` otherwise asks for kd ≈ 1110–1520).
//!
//! ## ωm
//! `wm = "auto"` takes the fastest ωm in [`wm_min`, `wm_max`] (24 grid points per decade, then
//! bisection to 1e-7) for which every gain is ≥ 0, the closed loop is stable (Routh–Hurwitz on
//! the exact characteristic polynomial, the L/R pole included), the gains are inside
//! `gain_limits` (if given), and — with `limits` — the actuator's peak stays inside
//! ±pwm_limit for the test move: by default a minimum-jerk move of `move_rad` in `move_s`
//! (0.2 rad in 0.2 s; per joint from `moves`, which `servoscore tune --score` fills with the
//! score's largest move), the loop's whole u(t) with the feedforward
//! ([`pmm::actuator_peak_for_move`]); or, with `step_rad`, a reference step
//! ([`pmm::actuator_peak`]: the larger of the loop's own u(t) for the step, the PID's
//! derivative impulse excepted, and the u that the reference model's step response needs).
//! An explicit ωm that fails any of these is an error naming the joint, the reason and the
//! working range. Without a motor and limits the second-order plant's PID loop works up to
//! any ωm, so `auto` lands on `wm_max`: give limits (or an explicit ωm) for physical gains.
//!
//! A plant with C < 0 (unstable alone: gravity tipping the joint) would need Ki = h0/δ1 < 0
//! under PID and PI-D, which no stable loop has: those structures then match s² and s³ with
//! Ki = |h0|/δ1 ([`Design::unstable_plant`]), and the loop is checked on the true plant.
//!
//! ## The integral time
//! Under PID and PI-D the matching gives Ki = h0/δ1, proportional to the joint's spring: on a
//! joint with almost none (a wrist, a light link) the integral takes minutes to take up a
//! static load. I-PD does not have this problem: its Ki = h2/δ3 = h2 ωm³ comes from the
//! inertia, and its integral time Kp/Ki ≈ δ1 is a fraction of a second on every joint, with
//! all three moments matched. An explicit `max_integral_time_s` raises a slower Ki to
//! Kp/max_integral_time_s under any structure; that gives up the matching there (all three
//! moments move, not only s¹), and the design says so: [`Design::integral_raised`] and
//! `integral_floor_s` in the gains' `design`, with the moments the loop then has.
//!
//! ## Feedforward and lag
//! With `feedforward = true` the gains carry u_ff = h1 ṙ + h2 r̈ (the inverse model without
//! its spring h0, which the integral holds), in hardware units per count/T and count/T² (the
//! X series' Feedforward 1st and 2nd Gain / 4; at most 4095.75 with `gain_limits =
//! "dynamixel-x"`). Every design reports the loop's ramp lag `lag_s` ([`pmm::ramp_lag`]: the
//! s¹ coefficient of e/r, h0/Ki = δ1 under PID), by which the engine advances that joint's
//! goals when it plays with feedforward.
//!
//! ## Structures on PID hardware
//! PID hardware (the `sim` plugin, Dynamixel X) applies kp, ki, kd to the error. PI-D and I-PD
//! take D (and for I-PD also P) on the measurement; the same law is PID on the error with the
//! reference prefiltered by F(s) = (Kp s + Ki)/(Kd s² + Kp s + Ki) (PI-D) or
//! Ki/(Kd s² + Kp s + Ki) (I-PD), which the gains carry ([`JointGains::prefilter`]) and the
//! engine applies to each joint's goals before they are sent. With feedforward the hardware
//! takes it on the goal it is sent (the prefiltered one); the actuator check and `lag_s`
//! count it so. Every design carries its [`JointGains::design`]: the structure, ωm and, for
//! `auto`, what bound it, the reference's δ1..δ3 and the loop's c1..c3 (equal where the
//! matching is exact), and the integral floor where one was applied.
//!
//! [`JointGains::prefilter`]: servoscore_plugin_sdk::JointGains::prefilter
//! [`JointGains::design`]: servoscore_plugin_sdk::JointGains::design
//!
//! ## Configuration (`[tuner.config]`, TOML)
//! `structure` = "pid" | "pi-d" | "i-pd" (default "pid"); `form` = "itae" (default; the
//! study's ITAE optimum 2.171, 1.782) | "itae-gl" (2.15, 1.75) | "binomial" (3, 3) |
//! "butterworth" (2, 2) | "bessel" (2.4662, 2.4329) | "cdm" (γ = 2.5, 2: 2.3208, 2.1544), or
//! `alpha = [α1, α2]` instead; `wm` = rad/s or "auto" (default); `move_rad`, `move_s`
//! (default 0.2, 0.2), `moves = { joint = [rad, s] }`, or `step_rad`; `wm_min`, `wm_max`
//! (default 0.1, 1000); `gain_limits = [kp, ki, kd]` (hardware units) or "dynamixel-x";
//! `feedforward` (default false); `max_integral_time_s` (default none: the matched Ki; 0
//! the same); `allow_structure_mismatch` (accepted for older configurations; no longer
//! needed, the prefilter realises PI-D and I-PD exactly).

pub mod design;
pub mod lti;
pub mod pmm;
pub mod poly;

pub use design::{Design, Settings, TestMove, Wm, design};
pub use pmm::{Pid, Plant, Reference, Structure};

use serde::Deserialize;
use servoscore_plugin_sdk::guest::TunerPlugin;
use servoscore_plugin_sdk::{Gains, IdentifiedModel, PluginError, Tuner, TunerInfo, x_series};

/// `wm` in the configuration: a number (rad/s) or "auto".
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum WmConfig {
    #[default]
    Auto,
    Fixed(f64),
}

impl<'de> Deserialize<'de> for WmConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = WmConfig;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number of rad/s or \"auto\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<WmConfig, E> {
                Ok(WmConfig::Fixed(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<WmConfig, E> {
                Ok(WmConfig::Fixed(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<WmConfig, E> {
                Ok(WmConfig::Fixed(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<WmConfig, E> {
                if v == "auto" {
                    Ok(WmConfig::Auto)
                } else {
                    Err(E::custom(format!(
                        "wm = \"{v}\": expected a number of rad/s or \"auto\""
                    )))
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// The Dynamixel X registers' largest gains (16383 raw) in the returned units: Position P, I,
/// D Gain / 128, / 65536, / 16.
pub const DYNAMIXEL_X_GAIN_LIMITS: [f64; 3] = [
    x_series::REGISTER_MAX / x_series::P_SCALE,
    x_series::REGISTER_MAX / x_series::I_SCALE,
    x_series::REGISTER_MAX / x_series::D_SCALE,
];

/// `gain_limits` in the configuration: `[kp, ki, kd]` or "dynamixel-x".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainLimits(pub [f64; 3]);

impl<'de> Deserialize<'de> for GainLimits {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = GainLimits;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("[kp, ki, kd] or \"dynamixel-x\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<GainLimits, E> {
                if v == "dynamixel-x" {
                    Ok(GainLimits(DYNAMIXEL_X_GAIN_LIMITS))
                } else {
                    Err(E::custom(format!(
                        "gain_limits = \"{v}\": expected [kp, ki, kd] or \"dynamixel-x\""
                    )))
                }
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<GainLimits, A::Error> {
                let mut out = [0.0; 3];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element::<f64>()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(serde::de::Error::invalid_length(4, &self));
                }
                Ok(GainLimits(out))
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// The structure in the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum StructureConfig {
    #[default]
    #[serde(rename = "pid")]
    Pid,
    #[serde(rename = "pi-d")]
    PiD,
    #[serde(rename = "i-pd")]
    IPd,
}

/// The configuration (see the crate documentation).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub structure: StructureConfig,
    /// A standard form's name (default "itae").
    #[serde(default)]
    pub form: Option<String>,
    /// Explicit α1, α2 instead of `form`.
    #[serde(default)]
    pub alpha: Option<[f64; 2]>,
    #[serde(default)]
    pub wm: WmConfig,
    /// The actuator check's reference: a step of this size, rad, instead of a move.
    #[serde(default)]
    pub step_rad: Option<f64>,
    /// The actuator check's minimum-jerk move: its size, rad, and duration, s.
    #[serde(default)]
    pub move_rad: Option<f64>,
    #[serde(default)]
    pub move_s: Option<f64>,
    /// Per joint: `joint = [rad, s]`, the move its actuator check uses (a score's largest).
    #[serde(default)]
    pub moves: std::collections::BTreeMap<String, [f64; 2]>,
    /// Velocity and acceleration feedforward from the inverse model.
    #[serde(default)]
    pub feedforward: bool,
    /// The longest integral time Kp/Ki, s (default none, or 0: the matched Ki, however slow).
    #[serde(default)]
    pub max_integral_time_s: Option<f64>,
    #[serde(default)]
    pub wm_min: Option<f64>,
    #[serde(default)]
    pub wm_max: Option<f64>,
    /// Upper limits of kp, ki, kd as returned (hardware units), or "dynamixel-x".
    #[serde(default)]
    pub gain_limits: Option<GainLimits>,
    #[serde(default)]
    pub allow_structure_mismatch: bool,
    /// Where `max_integral_time_s` raises Ki, restore the matched moments with a reference
    /// prefilter (default true); false: the raised loop keeps the moments it has.
    #[serde(default)]
    pub restore_moments: Option<bool>,
}

/// The default move of the actuator check: 0.2 rad in 0.2 s (minimum jerk; 1.9 rad/s peak).
pub const DEFAULT_MOVE: TestMove = TestMove::MinJerk {
    rad: 0.2,
    seconds: 0.2,
};
/// The X series' feedforward registers hold 16383 = value × 4.
pub const DYNAMIXEL_X_FEEDFORWARD_LIMIT: f64 = x_series::REGISTER_MAX / x_series::FF_SCALE;
/// The default range `auto` searches, rad/s.
pub const DEFAULT_WM_RANGE: (f64, f64) = (0.1, 1000.0);

/// The PMM tuner.
#[derive(Debug, Clone)]
pub struct Pmm {
    settings: Settings,
}

impl Pmm {
    /// A tuner with these settings (checked by [`TunerPlugin::new`] when built from a config).
    pub fn with_settings(settings: Settings) -> Pmm {
        Pmm { settings }
    }

    /// Its settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Every joint's full design (ωm, continuous gains, actuator peak, plant).
    pub fn designs(&self, model: &IdentifiedModel) -> Result<Vec<Design>, PluginError> {
        model
            .joints
            .iter()
            .map(|j| design(j, &self.settings).map_err(PluginError))
            .collect()
    }
}

fn positive(name: &str, v: f64) -> Result<f64, PluginError> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(PluginError(format!(
            "{name} = {v} must be a positive number"
        )))
    }
}

impl Tuner for Pmm {
    fn describe(&self) -> TunerInfo {
        let s = &self.settings;
        let wm = match s.wm {
            Wm::Fixed(w) => format!("ωm = {w} rad/s"),
            Wm::Auto => format!(
                "ωm auto (the fastest in [{}, {}] rad/s with gains ≥ 0, a stable loop and, with actuator limits, the PWM inside its limit for {}{})",
                s.wm_range.0,
                s.wm_range.1,
                s.test_move,
                if s.moves.is_empty() {
                    ""
                } else {
                    " or the joint's own move"
                }
            ),
        };
        let limits = s.gain_limits.map_or(String::new(), |[kp, ki, kd]| {
            format!("; gains at most kp {kp}, ki {ki}, kd {kd}")
        });
        let ff = if s.feedforward {
            "; velocity and acceleration feedforward from the inverse model"
        } else {
            ""
        };
        let integral = s
            .max_integral_time_s
            .map_or(String::new(), |t| format!("; Ki at least Kp/{t} s"));
        TunerInfo {
            name: "pmm".into(),
            description: format!(
                "partial model matching (Kitamori): {} ({}) matched to the 3rd-order reference {}; {wm}{limits}{integral}{ff}",
                s.structure.name(),
                s.structure.law(),
                s.reference.describe()
            ),
        }
    }

    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        Ok(Gains {
            joints: self.designs(model)?.into_iter().map(|d| d.gains).collect(),
        })
    }
}

impl TunerPlugin for Pmm {
    const NAME: &'static str = "pmm";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    fn new(config: Config) -> Result<Self, PluginError> {
        let structure = match config.structure {
            StructureConfig::Pid => Structure::Pid,
            StructureConfig::PiD => Structure::PiD,
            StructureConfig::IPd => Structure::IPd,
        };
        let reference = match (&config.form, config.alpha) {
            (Some(_), Some(_)) => {
                return Err(PluginError(
                    "give either form or alpha = [α1, α2], not both".into(),
                ));
            }
            (None, Some([a1, a2])) => {
                positive("alpha[0]", a1)?;
                positive("alpha[1]", a2)?;
                if a1 * a2 <= 1.0 {
                    return Err(PluginError(format!(
                        "alpha = [{a1}, {a2}]: the reference model 1/(1 + α1 s + α2 s² + s³) is \
                         unstable unless α1·α2 > 1"
                    )));
                }
                Reference {
                    name: "alpha".into(),
                    alpha1: a1,
                    alpha2: a2,
                }
            }
            (form, None) => {
                let name = form.as_deref().unwrap_or("itae");
                Reference::named(name).ok_or_else(|| {
                    PluginError(format!(
                        "unknown form \"{name}\"; the forms are {}, or alpha = [α1, α2]",
                        Reference::NAMES.join(", ")
                    ))
                })?
            }
        };
        let wm = match config.wm {
            WmConfig::Auto => Wm::Auto,
            WmConfig::Fixed(w) => Wm::Fixed(positive("wm", w)?),
        };
        let test_move = match (config.step_rad, config.move_rad, config.move_s) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(PluginError(
                    "give either step_rad or move_rad and move_s, not both".into(),
                ));
            }
            (Some(rad), None, None) => TestMove::Step {
                rad: positive("step_rad", rad)?,
            },
            (None, rad, seconds) => {
                let TestMove::MinJerk {
                    rad: default_rad,
                    seconds: default_s,
                } = DEFAULT_MOVE
                else {
                    unreachable!("the default is a move")
                };
                TestMove::MinJerk {
                    rad: positive("move_rad", rad.unwrap_or(default_rad))?,
                    seconds: positive("move_s", seconds.unwrap_or(default_s))?,
                }
            }
        };
        let mut moves = std::collections::BTreeMap::new();
        for (joint, [rad, seconds]) in &config.moves {
            moves.insert(
                joint.clone(),
                TestMove::MinJerk {
                    rad: positive(&format!("moves.{joint}[0] (rad)"), *rad)?,
                    seconds: positive(&format!("moves.{joint}[1] (s)"), *seconds)?,
                },
            );
        }
        let wm_min = positive("wm_min", config.wm_min.unwrap_or(DEFAULT_WM_RANGE.0))?;
        let wm_max = positive("wm_max", config.wm_max.unwrap_or(DEFAULT_WM_RANGE.1))?;
        if wm_min >= wm_max {
            return Err(PluginError(format!(
                "wm_min = {wm_min} must be below wm_max = {wm_max}"
            )));
        }
        let gain_limits = config.gain_limits.map(|l| l.0);
        if let Some(limits) = gain_limits {
            for (name, v) in ["kp", "ki", "kd"].iter().zip(limits) {
                positive(&format!("gain_limits ({name})"), v)?;
            }
        }
        Ok(Pmm {
            settings: Settings {
                structure,
                reference,
                wm,
                test_move,
                moves,
                wm_range: (wm_min, wm_max),
                gain_limits,
                feedforward: config.feedforward,
                restore_moments: config.restore_moments.unwrap_or(true),
                max_integral_time_s: match config.max_integral_time_s {
                    None | Some(0.0) => None,
                    Some(t) => Some(positive("max_integral_time_s", t)?),
                },
                // The X series' register bound goes with its P, I, D bounds.
                feedforward_limit: (gain_limits == Some(DYNAMIXEL_X_GAIN_LIMITS))
                    .then_some(DYNAMIXEL_X_FEEDFORWARD_LIMIT),
            },
        })
    }
}
