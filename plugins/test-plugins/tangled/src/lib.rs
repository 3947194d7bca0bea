//! A test instrument with two keys swapped, as if wired wrongly: one key every 10 mm from C4 for
//! two octaves, except that E4 is pressed where F4 is and F4 where E4 is. Every answer is a
//! valid press, so only a check of the whole range (`servoscore plugins check`: the map must be
//! monotonic) finds it.

use servoscore_plugin_sdk::PluginError;
use servoscore_test_plugin_keys::{Keys, KeysBehaviour, NoConfig, Row};

/// E4 and F4, counted from C4.
const SWAPPED: (f64, f64) = (4.0, 5.0);

/// The instrument.
#[derive(Debug)]
pub struct Tangled;

impl KeysBehaviour for Tangled {
    const NAME: &'static str = "tangled";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const DESCRIPTION: &'static str = "a test instrument whose E4 and F4 keys are swapped";
    type Config = NoConfig;

    fn new(_config: NoConfig) -> Result<Self, PluginError> {
        Ok(Tangled)
    }

    /// C4 to C6.
    fn row(&self) -> Row {
        Row::new(60.0, 25)
    }

    fn place(&self, key: f64, position_mm: f64) -> f64 {
        let spacing = self.row().spacing_mm;
        if key == SWAPPED.0 {
            SWAPPED.1 * spacing
        } else if key == SWAPPED.1 {
            SWAPPED.0 * spacing
        } else {
            position_mm
        }
    }
}

servoscore_plugin_sdk::export_plugin!(instrument: Keys<Tangled>);
