//! An ordinary test instrument: one key every 10 mm from C4, two octaves. The tests build it
//! with `-C panic=abort`, so that its descriptor says `panic_unwind = 0` and the engine must
//! refuse it (a panic in such a library would abort the engine); built normally it loads fine.

use servoscore_plugin_sdk::PluginError;
use servoscore_test_plugin_keys::{Keys, KeysBehaviour, NoConfig, Row};

/// The instrument: the row of keys, nothing more.
#[derive(Debug)]
pub struct Plain;

impl KeysBehaviour for Plain {
    const NAME: &'static str = "abort";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const DESCRIPTION: &'static str =
        "a plain test instrument (built with panic=abort by the tests)";
    type Config = NoConfig;

    fn new(_config: NoConfig) -> Result<Self, PluginError> {
        Ok(Plain)
    }

    /// C4 to C6.
    fn row(&self) -> Row {
        Row::new(60.0, 25)
    }
}

servoscore_plugin_sdk::export_plugin!(instrument: Keys<Plain>);
