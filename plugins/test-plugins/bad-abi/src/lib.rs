//! A test plugin from a future SDK: it exports `servoscore_plugin_entry` by hand (no
//! `export_plugin!`) and its descriptor claims ABI version 999. Everything else is a real,
//! working instrument, exactly as [`guest::descriptor`] builds it, so the only thing wrong is the
//! version, and the engine must refuse the library before it reads any other field.

use std::ffi::c_void;

use servoscore_plugin_sdk::PluginError;
use servoscore_plugin_sdk::abi::{InstrumentVTable, KIND_INSTRUMENT, PluginDescriptor};
use servoscore_plugin_sdk::guest::{self, InstrumentPlugin};
use servoscore_test_plugin_keys::{Keys, KeysBehaviour, NoConfig, Row};

/// The ABI version this library claims.
pub const CLAIMED_ABI_VERSION: u32 = 999;

/// A one-key instrument at 440 Hz.
#[derive(Debug)]
pub struct Future;

impl KeysBehaviour for Future {
    const NAME: &'static str = "bad-abi";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const DESCRIPTION: &'static str = "a test instrument that claims ABI version 999";
    type Config = NoConfig;

    fn new(_config: NoConfig) -> Result<Self, PluginError> {
        Ok(Future)
    }

    /// A4 alone, at 0 mm.
    fn row(&self) -> Row {
        Row::new(69.0, 1).pressed(1.0)
    }
}

static VTABLE: InstrumentVTable = guest::instrument_vtable::<Keys<Future>>();

/// The real descriptor `export_plugin!` would export, with only the version changed.
static DESCRIPTOR: PluginDescriptor = PluginDescriptor {
    abi_version: CLAIMED_ABI_VERSION,
    ..guest::descriptor(
        KIND_INSTRUMENT,
        <Keys<Future> as InstrumentPlugin>::NAME,
        <Keys<Future> as InstrumentPlugin>::VERSION,
        cfg!(panic = "unwind"),
        &VTABLE as *const InstrumentVTable as *const c_void,
    )
};

/// The servoscore plugin entry point, written by hand.
#[unsafe(no_mangle)]
pub extern "C" fn servoscore_plugin_entry() -> *const PluginDescriptor {
    &DESCRIPTOR
}
