//! # servoscore plugin SDK
//!
//! Everything a servoscore plugin implements, and the data that crosses between the engine and a
//! plugin. Built-in plugins are linked into the engine and called through the Rust traits here;
//! dynamic plugins are loaded at run time through the frozen C ABI ([`abi`], [`guest`]), which
//! wraps exactly these traits, so every type that crosses is deliberately plain: numbers,
//! `String`s, small enums with explicit numeric values, and no references into engine state.
//!
//! * [`instrument`]: the [`Instrument`] trait (how a pitch becomes a press position) and its types.
//! * [`pitch_map`]: [`PitchMap`], a monotone Hz → press-position map interpolated in log-frequency.
//! * [`calibration`]: the calibration file format a [`PitchMap`] is loaded from.
//! * [`pitch`]: note names, MIDI numbers and Hz.
//! * [`tuner`] and [`hardware`]: the controller-tuning and hardware plugin kinds.
//! * [`schema`]: [`ConfigKey`], the configuration keys a plugin declares.
//! * [`abi`]: the frozen C ABI that dynamic plugins are loaded through.

pub mod abi;
pub mod calibration;
pub mod guest;
pub mod hardware;
pub mod instrument;
pub mod pitch;
pub mod pitch_map;
pub mod schema;
pub mod tuner;

/// A plugin's own error, in its words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct PluginError(pub String);

pub use calibration::{Calibration, CalibrationError, Measurement, PointRecord};
pub use hardware::{
    Hardware, HardwareError, HardwareInfo, JointGoal, JointInfo, JointState, ROBOT_CONFIG_KEY,
};
pub use instrument::{
    ArgValue, Articulation, CommandArg, CommandSpec, Instrument, InstrumentCommand,
    InstrumentError, InstrumentInfo, NoteRequest, ParamKind, ParamSpec, PressTarget, Timing,
};
pub use pitch_map::{CalibrationPoint, PitchMap, PitchMapError};
pub use schema::ConfigKey;
pub use tuner::{
    ActuatorLimits, Gains, GainsDesign, IdentifiedModel, JointGains, JointModel, MotorParams,
    Prefilter, Tuner, TunerInfo, XSeriesGains, x_series,
};
