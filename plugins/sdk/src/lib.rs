//! # servoscore plugin SDK
//!
//! Everything a servoscore plugin implements, and the data that crosses between the engine and a
//! plugin. Today the engine links its plugins statically and talks to them through the Rust
//! traits here; the run-time plugin ABI (a later stage) wraps exactly these traits, so every type
//! that crosses is deliberately plain: numbers, `String`s, small enums with explicit numeric
//! values, and no references into engine state.
//!
//! * [`instrument`]: the [`Instrument`] trait (how a pitch becomes a press position) and its types.
//! * [`pitch_map`]: [`PitchMap`], a monotone Hz → press-position map interpolated in log-frequency.
//! * [`calibration`]: the calibration file format a [`PitchMap`] is loaded from.
//! * [`pitch`]: note names, MIDI numbers and Hz.

pub mod calibration;
pub mod instrument;
pub mod pitch;
pub mod pitch_map;

pub use calibration::{Calibration, CalibrationError};
pub use instrument::{
    ArgValue, Articulation, CommandArg, CommandSpec, Instrument, InstrumentCommand,
    InstrumentError, InstrumentInfo, NoteRequest, ParamKind, ParamSpec, PressTarget, Timing,
};
pub use pitch_map::{CalibrationPoint, PitchMap, PitchMapError};
