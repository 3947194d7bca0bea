//! A test instrument that panics on purpose, to check that the engine survives a plugin panic and
//! poisons the instance: `press_target` panics for any pitch above A4 (and works at or below it),
//! and the `\boom()` command always panics. One key every 10 mm (by default) from C3 up to C6.

use serde::Deserialize;
use servoscore_plugin_sdk::{CommandSpec, InstrumentCommand, NoteRequest, PluginError};
use servoscore_test_plugin_keys::{Keys, KeysBehaviour, Row};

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

impl KeysBehaviour for Panicky {
    const NAME: &'static str = "panicky";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const DESCRIPTION: &'static str = "a test instrument that panics above A4 and on \\boom()";
    type Config = PanickyConfig;

    fn new(config: PanickyConfig) -> Result<Self, PluginError> {
        if !config.spacing_mm.is_finite() || config.spacing_mm <= 0.0 {
            return Err(PluginError(format!(
                "spacing_mm must be positive, not {}",
                config.spacing_mm
            )));
        }
        // Proves that a plugin's log lines reach the engine's log (tests/tests/rigs.rs); logged
        // here, so that the target is this crate.
        log::info!("keys {} mm apart", config.spacing_mm);
        Ok(Panicky {
            spacing_mm: config.spacing_mm,
        })
    }

    fn row(&self) -> Row {
        Row::new(LOWEST_MIDI, (HIGHEST_MIDI - LOWEST_MIDI) as u32 + 1).spaced(self.spacing_mm)
    }

    fn commands(&self) -> Vec<CommandSpec> {
        vec![CommandSpec {
            name: "boom".into(),
            params: vec![],
            help: "panics".into(),
        }]
    }

    fn before_press(&self, note: &NoteRequest) {
        if note.midi > A4_MIDI {
            panic!("panicky: MIDI {} is above A4", note.midi);
        }
    }

    fn on_command(&mut self, command: &InstrumentCommand) {
        if command.name == "boom" {
            panic!("panicky: \\boom()");
        }
    }
}

servoscore_plugin_sdk::export_plugin!(instrument: Keys<Panicky>);
