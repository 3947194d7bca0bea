//! A test instrument that panics on purpose, to check that the engine survives a plugin panic and
//! poisons the instance: `press_target` panics for any pitch above A4 (and works at or below it),
//! and the `\boom()` command always panics. One key every 10 mm (by default) from C3 up to C6.

use serde::Deserialize;
use servoscore_plugin_sdk::guest::InstrumentPlugin;
use servoscore_plugin_sdk::pitch::midi_to_hz;
use servoscore_plugin_sdk::{
    CommandSpec, Instrument, InstrumentCommand, InstrumentError, InstrumentInfo, NoteRequest,
    PluginError, PressTarget, Timing,
};

/// C3: the lowest key.
const LOWEST_MIDI: f64 = 48.0;
/// C6: the highest key it claims to have.
const HIGHEST_MIDI: f64 = 84.0;
/// A4: `press_target` panics for anything higher.
const A4_MIDI: f64 = 69.0;

/// The panicking instrument.
#[derive(Debug)]
pub struct Panicky {
    spacing_mm: f64,
}

/// Its configuration.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanickyConfig {
    /// The distance between two keys.
    #[serde(default = "default_spacing")]
    pub spacing_mm: f64,
}

fn default_spacing() -> f64 {
    10.0
}

impl Instrument for Panicky {
    fn describe(&self) -> InstrumentInfo {
        InstrumentInfo {
            name: "panicky".into(),
            description: "a test instrument that panics above A4 and on \\boom()".into(),
            min_hz: midi_to_hz(LOWEST_MIDI, 440.0),
            max_hz: midi_to_hz(HIGHEST_MIDI, 440.0),
            articulations: vec![],
            commands: vec![CommandSpec {
                name: "boom".into(),
                params: vec![],
                help: "panics".into(),
            }],
            calibration_source: "none".into(),
            calibration_nominal: true,
        }
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        if note.midi > A4_MIDI {
            panic!("panicky: MIDI {} is above A4", note.midi);
        }
        let key = note.midi.round() - LOWEST_MIDI;
        if key < 0.0 {
            let info = self.describe();
            return Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz: info.min_hz,
                max_hz: info.max_hz,
            });
        }
        Ok(PressTarget {
            position_mm: self.spacing_mm * key,
            depth_mm: 2.0,
        })
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let key = (position_mm / self.spacing_mm).round();
        (0.0..=HIGHEST_MIDI - LOWEST_MIDI)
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
        if command.name == "boom" {
            panic!("panicky: \\boom()");
        }
        Err(InstrumentError::UnknownCommand {
            name: command.name.clone(),
        })
    }
}

impl InstrumentPlugin for Panicky {
    const NAME: &'static str = "panicky";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = PanickyConfig;

    fn new(config: PanickyConfig) -> Result<Self, PluginError> {
        if !config.spacing_mm.is_finite() || config.spacing_mm <= 0.0 {
            return Err(PluginError(format!(
                "spacing_mm must be positive, not {}",
                config.spacing_mm
            )));
        }
        // Proves that a plugin's log lines reach the engine's log (tests/tests/rigs.rs).
        log::info!("keys {} mm apart", config.spacing_mm);
        Ok(Panicky {
            spacing_mm: config.spacing_mm,
        })
    }
}

servoscore_plugin_sdk::export_plugin!(instrument: Panicky);
