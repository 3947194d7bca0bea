//! An ordinary test instrument: one key every 10 mm from C4, two octaves. The tests build it
//! with `-C panic=abort`, so that its descriptor says `panic_unwind = 0` and the engine must
//! refuse it (a panic in such a library would abort the engine); built normally it loads fine.

use serde::Deserialize;
use servoscore_plugin_sdk::guest::InstrumentPlugin;
use servoscore_plugin_sdk::pitch::midi_to_hz;
use servoscore_plugin_sdk::{
    Instrument, InstrumentCommand, InstrumentError, InstrumentInfo, NoteRequest, PluginError,
    PressTarget, Timing,
};

const LOWEST_MIDI: f64 = 60.0;
const KEYS: f64 = 25.0;

/// The instrument.
#[derive(Debug)]
pub struct Plain;

/// Its configuration: none.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlainConfig {}

impl Instrument for Plain {
    fn describe(&self) -> InstrumentInfo {
        InstrumentInfo {
            name: "abort".into(),
            description: "a plain test instrument (built with panic=abort by the tests)".into(),
            min_hz: midi_to_hz(LOWEST_MIDI, 440.0),
            max_hz: midi_to_hz(LOWEST_MIDI + KEYS - 1.0, 440.0),
            articulations: vec![],
            commands: vec![],
            calibration_source: "none".into(),
            calibration_nominal: true,
        }
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        let key = note.midi.round() - LOWEST_MIDI;
        if !(0.0..KEYS).contains(&key) {
            let info = self.describe();
            return Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz: info.min_hz,
                max_hz: info.max_hz,
            });
        }
        Ok(PressTarget {
            position_mm: 10.0 * key,
            depth_mm: 2.0,
        })
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let key = (position_mm / 10.0).round();
        (0.0..KEYS)
            .contains(&key)
            .then(|| midi_to_hz(LOWEST_MIDI + key, 440.0))
    }

    fn timing(&self) -> Timing {
        Timing {
            approach_s: 0.02,
            min_lift_s: 0.01,
            legato_glide_s: 0.0,
        }
    }

    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        Err(InstrumentError::UnknownCommand {
            name: command.name.clone(),
        })
    }
}

impl InstrumentPlugin for Plain {
    const NAME: &'static str = "abort";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = PlainConfig;

    fn new(_config: PlainConfig) -> Result<Self, PluginError> {
        Ok(Plain)
    }
}

servoscore_plugin_sdk::export_plugin!(instrument: Plain);
