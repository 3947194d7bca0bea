//! A test plugin from a future SDK: it exports `servoscore_plugin_entry` by hand (no
//! `export_plugin!`) and its descriptor claims ABI version 999. Everything else is a real,
//! working instrument, exactly as [`guest::descriptor`] builds it, so the only thing wrong is the
//! version, and the engine must refuse the library before it reads any other field.

use std::ffi::c_void;

use serde::Deserialize;
use servoscore_plugin_sdk::abi::{InstrumentVTable, KIND_INSTRUMENT, PluginDescriptor};
use servoscore_plugin_sdk::guest::{self, InstrumentPlugin};
use servoscore_plugin_sdk::{
    Instrument, InstrumentCommand, InstrumentError, InstrumentInfo, NoteRequest, PluginError,
    PressTarget, Timing,
};

/// The ABI version this library claims.
pub const CLAIMED_ABI_VERSION: u32 = 999;

/// A one-key instrument at 440 Hz.
#[derive(Debug)]
pub struct Future;

/// Its configuration: none.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FutureConfig {}

impl Instrument for Future {
    fn describe(&self) -> InstrumentInfo {
        InstrumentInfo {
            name: "bad-abi".into(),
            description: "a test instrument that claims ABI version 999".into(),
            min_hz: 440.0,
            max_hz: 440.0,
            articulations: vec![],
            commands: vec![],
            calibration_source: "none".into(),
            calibration_nominal: true,
        }
    }

    fn press_target(&self, _note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        Ok(PressTarget {
            position_mm: 0.0,
            depth_mm: 1.0,
        })
    }

    fn pitch_at(&self, _position_mm: f64) -> Option<f64> {
        Some(440.0)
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

impl InstrumentPlugin for Future {
    const NAME: &'static str = "bad-abi";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = FutureConfig;

    fn new(_config: FutureConfig) -> Result<Self, PluginError> {
        Ok(Future)
    }
}

static VTABLE: InstrumentVTable = guest::instrument_vtable::<Future>();

/// The real descriptor `export_plugin!` would export, with only the version changed.
static DESCRIPTOR: PluginDescriptor = PluginDescriptor {
    abi_version: CLAIMED_ABI_VERSION,
    ..guest::descriptor(
        KIND_INSTRUMENT,
        <Future as InstrumentPlugin>::NAME,
        <Future as InstrumentPlugin>::VERSION,
        cfg!(panic = "unwind"),
        &VTABLE as *const InstrumentVTable as *const c_void,
    )
};

/// The servoscore plugin entry point, written by hand.
#[unsafe(no_mangle)]
pub extern "C" fn servoscore_plugin_entry() -> *const PluginDescriptor {
    &DESCRIPTOR
}
