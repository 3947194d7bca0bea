//! Host-side adapters: a loaded plugin instance behind the SDK's Rust traits.
//!
//! Each adapter owns one instance and destroys it through the plugin's own `destroy`. A call
//! that panicked inside the plugin poisons the instance: every later call fails without
//! entering the plugin. Text from the plugin is copied into host-owned strings; the hardware
//! adapter reuses one error buffer so that its control-loop calls do not allocate.

use std::cell::{Cell, RefCell};
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};

use servoscore_plugin_sdk::abi::{self, FfiStr, Instance, Status, StrSink};
use servoscore_plugin_sdk::{
    Gains, Hardware, HardwareError, HardwareInfo, IdentifiedModel, Instrument, InstrumentCommand,
    InstrumentError, InstrumentInfo, NoteRequest, PluginError, PressTarget, Timing, Tuner,
    TunerInfo,
};

use servoscore_plugin_sdk::hardware::{JointGoal, JointState};

use super::loader::Library;
use super::{PluginError as LoadError, PluginSource};

/// Appends the plugin's text to the `String` behind `ctx`. Never unwinds into the plugin.
unsafe extern "C" fn append(ctx: *mut c_void, text: FfiStr) {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the host passed a `String` as the context; the plugin passes a valid string.
        let buffer = unsafe { &mut *(ctx as *mut String) };
        match unsafe { text.as_str() } {
            Ok(s) => buffer.push_str(s),
            Err(_) => buffer.push_str("(text that is not UTF-8)"),
        }
    }));
}

fn sink(buffer: &mut String) -> StrSink {
    StrSink {
        ctx: buffer as *mut String as *mut c_void,
        write: append,
    }
}

/// A failed call: its status and the plugin's message.
struct Failure {
    status: Status,
    message: String,
}

/// State shared by the three adapters.
struct Handle {
    library: &'static Library,
    instance: Instance,
    poisoned: Cell<bool>,
}

// SAFETY: plugin instances are `Send` by the SDK's contract (the traits require it), and the
// engine calls one instance from one thread at a time.
unsafe impl Send for Handle {}

impl Handle {
    fn name(&self) -> String {
        format!(
            "plugin '{}' ({})",
            self.library.meta.name,
            self.library.path.display()
        )
    }

    /// Calls into the plugin unless poisoned; a panic there poisons the instance.
    fn call(
        &self,
        op: &str,
        err: &mut String,
        f: impl FnOnce(StrSink) -> Status,
    ) -> Result<(), Failure> {
        if self.poisoned.get() {
            return Err(Failure {
                status: abi::STATUS_PANICKED,
                message: format!(
                    "{} panicked earlier and is disabled; {op} refused",
                    self.name()
                ),
            });
        }
        err.clear();
        let status = f(sink(err));
        match status {
            abi::STATUS_OK => Ok(()),
            abi::STATUS_PANICKED => {
                self.poisoned.set(true);
                Err(Failure {
                    status,
                    message: format!(
                        "{} panicked in {op} and is now disabled: {err}",
                        self.name()
                    ),
                })
            }
            _ => Err(Failure {
                status,
                message: err.clone(),
            }),
        }
    }

    fn create(
        library: &'static Library,
        create: abi::CreateFn,
        config: &str,
    ) -> Result<Handle, LoadError> {
        let mut err = String::new();
        let mut instance: Instance = std::ptr::null_mut();
        // SAFETY: valid config text, out pointer and sink for the call.
        let status = unsafe { create(FfiStr::new(config), &mut instance, sink(&mut err)) };
        if status != abi::STATUS_OK || instance.is_null() {
            let message = if status == abi::STATUS_PANICKED {
                format!("it panicked while starting: {err}")
            } else {
                err
            };
            return Err(LoadError::Create {
                plugin: PluginSource::Path(library.path.clone()),
                message,
            });
        }
        Ok(Handle {
            library,
            instance,
            poisoned: Cell::new(false),
        })
    }

    fn destroy(&self, destroy: abi::DestroyFn) {
        // SAFETY: the instance came from this library's `create` and is not used after this.
        let _ = catch_unwind(AssertUnwindSafe(|| unsafe { destroy(self.instance) }));
    }
}

/// Creates an instance and asks for its description: the start of every kind's adapter.
/// An instance whose description cannot be read is destroyed again.
fn start<T: serde::de::DeserializeOwned>(
    library: &'static Library,
    (create, destroy, describe): (abi::CreateFn, abi::DestroyFn, abi::DescribeFn),
    config: &str,
) -> Result<(Handle, T), LoadError> {
    let handle = Handle::create(library, create, config)?;
    match describe_json(&handle, describe) {
        Ok(info) => Ok((handle, info)),
        Err(message) => {
            handle.destroy(destroy);
            Err(LoadError::Create {
                plugin: PluginSource::Path(library.path.clone()),
                message,
            })
        }
    }
}

/// Reads a JSON description through a kind's `describe`.
fn describe_json<T: serde::de::DeserializeOwned>(
    handle: &Handle,
    describe: abi::DescribeFn,
) -> Result<T, String> {
    let (mut out, mut err) = (String::new(), String::new());
    handle
        .call("describe", &mut err, |e| {
            // SAFETY: a live instance and valid sinks.
            unsafe { describe(handle.instance, sink(&mut out), e) }
        })
        .map_err(|f| f.message)?;
    serde_json::from_str(&out)
        .map_err(|e| format!("{} described itself in unreadable JSON: {e}", handle.name()))
}

/// The configuration keys a library declares: `Ok(None)` when it declares none (or was built
/// before the descriptor had `config_schema`).
pub(super) fn config_schema(
    library: &'static Library,
) -> Result<Option<Vec<servoscore_plugin_sdk::ConfigKey>>, LoadError> {
    let Some(schema) = library.config_schema else {
        return Ok(None);
    };
    let (mut out, mut err) = (String::new(), String::new());
    // SAFETY: valid sinks for the call; the function needs no instance.
    let status = catch_unwind(AssertUnwindSafe(|| unsafe {
        schema(sink(&mut out), sink(&mut err))
    }))
    .unwrap_or(abi::STATUS_PANICKED);
    let problem = match status {
        abi::STATUS_OK => match serde_json::from_str(&out) {
            Ok(keys) => return Ok(Some(keys)),
            Err(e) => format!("its configuration schema is unreadable JSON: {e}"),
        },
        abi::STATUS_UNSUPPORTED => return Ok(None),
        abi::STATUS_PANICKED => format!("it panicked writing its configuration schema: {err}"),
        _ => format!("it could not write its configuration schema: {err}"),
    };
    Err(LoadError::Descriptor {
        path: library.path.clone(),
        problem,
    })
}

// ---------------------------------------------------------------- instrument

pub(crate) struct DynInstrument {
    handle: Handle,
    vtable: &'static abi::InstrumentVTable,
    /// Asked once: the description is also what a poisoned instrument still answers.
    info: InstrumentInfo,
}

impl DynInstrument {
    pub fn create(library: &'static Library, config: &str) -> Result<DynInstrument, LoadError> {
        // SAFETY: the loader checked that this library is an instrument.
        let vtable: &'static abi::InstrumentVTable = unsafe { library.vtable() };
        let (handle, info) = start(
            library,
            (vtable.create, vtable.destroy, vtable.describe),
            config,
        )?;
        Ok(DynInstrument {
            handle,
            vtable,
            info,
        })
    }
}

impl Drop for DynInstrument {
    fn drop(&mut self) {
        self.handle.destroy(self.vtable.destroy);
    }
}

impl Instrument for DynInstrument {
    fn describe(&self) -> InstrumentInfo {
        self.info.clone()
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        let request = abi::NoteRequestC {
            hz: note.hz,
            midi: note.midi,
            velocity: note.velocity as u32,
            articulation: note.articulation.0,
        };
        let mut out = abi::PressTargetC::default();
        let mut err = String::new();
        match self.handle.call("press_target", &mut err, |e| {
            // SAFETY: a live instance and valid pointers for the call.
            unsafe { (self.vtable.press_target)(self.handle.instance, &request, &mut out, e) }
        }) {
            Ok(()) => Ok(PressTarget {
                position_mm: out.position_mm,
                depth_mm: out.depth_mm,
            }),
            Err(f) if f.status == abi::STATUS_OUT_OF_RANGE => Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz: self.info.min_hz,
                max_hz: self.info.max_hz,
            }),
            Err(f) => Err(InstrumentError::Other(f.message)),
        }
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let (mut hz, mut found) = (0.0, 0u32);
        let mut err = String::new();
        self.handle
            .call("pitch_at", &mut err, |e| {
                // SAFETY: a live instance and valid pointers for the call.
                unsafe {
                    (self.vtable.pitch_at)(
                        self.handle.instance,
                        position_mm,
                        &mut hz,
                        &mut found,
                        e,
                    )
                }
            })
            .ok()
            .filter(|_| found == 1)
            .map(|_| hz)
    }

    fn timing(&self) -> Timing {
        let mut out = abi::TimingC::default();
        let mut err = String::new();
        let ok = self.handle.call("timing", &mut err, |e| {
            // SAFETY: a live instance and a valid pointer for the call.
            unsafe { (self.vtable.timing)(self.handle.instance, &mut out, e) }
        });
        if ok.is_err() {
            log::warn!("{}: timing failed, using zeros", self.handle.name());
        }
        Timing {
            approach_s: out.approach_s,
            min_lift_s: out.min_lift_s,
            legato_glide_s: out.legato_glide_s,
        }
    }

    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        let json =
            serde_json::to_string(command).map_err(|e| InstrumentError::Other(e.to_string()))?;
        let mut err = String::new();
        self.handle
            .call("apply_command", &mut err, |e| {
                // SAFETY: a live instance and a valid string for the call.
                unsafe { (self.vtable.apply_command)(self.handle.instance, FfiStr::new(&json), e) }
            })
            .map_err(|f| {
                if f.status == abi::STATUS_PANICKED {
                    InstrumentError::Other(f.message)
                } else {
                    InstrumentError::BadArgument {
                        command: command.name.clone(),
                        message: format!("{} ({})", f.message, self.handle.name()),
                    }
                }
            })
    }
}

// ---------------------------------------------------------------- tuner

pub(crate) struct DynTuner {
    handle: Handle,
    vtable: &'static abi::TunerVTable,
    info: TunerInfo,
}

impl DynTuner {
    pub fn create(library: &'static Library, config: &str) -> Result<DynTuner, LoadError> {
        // SAFETY: the loader checked that this library is a tuner.
        let vtable: &'static abi::TunerVTable = unsafe { library.vtable() };
        let (handle, info) = start(
            library,
            (vtable.create, vtable.destroy, vtable.describe),
            config,
        )?;
        Ok(DynTuner {
            handle,
            vtable,
            info,
        })
    }
}

impl Drop for DynTuner {
    fn drop(&mut self) {
        self.handle.destroy(self.vtable.destroy);
    }
}

impl Tuner for DynTuner {
    fn describe(&self) -> TunerInfo {
        self.info.clone()
    }

    fn compute_gains(&self, model: &IdentifiedModel) -> Result<Gains, PluginError> {
        let json = serde_json::to_string(model).map_err(|e| PluginError(e.to_string()))?;
        let (mut out, mut err) = (String::new(), String::new());
        self.handle
            .call("compute_gains", &mut err, |e| {
                // SAFETY: a live instance, a valid string and sinks for the call.
                unsafe {
                    (self.vtable.compute_gains)(
                        self.handle.instance,
                        FfiStr::new(&json),
                        sink(&mut out),
                        e,
                    )
                }
            })
            .map_err(|f| PluginError(f.message))?;
        serde_json::from_str(&out).map_err(|e| {
            PluginError(format!(
                "{} returned unreadable gains: {e}",
                self.handle.name()
            ))
        })
    }
}

// ---------------------------------------------------------------- hardware

pub(crate) struct DynHardware {
    handle: Handle,
    vtable: &'static abi::HardwareVTable,
    info: HardwareInfo,
    /// Reused by the control-loop calls, which must not allocate.
    err: RefCell<String>,
}

impl DynHardware {
    pub fn create(library: &'static Library, config: &str) -> Result<DynHardware, LoadError> {
        // SAFETY: the loader checked that this library is a hardware plugin.
        let vtable: &'static abi::HardwareVTable = unsafe { library.vtable() };
        let (handle, info) = start(
            library,
            (vtable.create, vtable.destroy, vtable.describe),
            config,
        )?;
        Ok(DynHardware {
            handle,
            vtable,
            info,
            err: RefCell::new(String::with_capacity(512)),
        })
    }

    fn call(&self, op: &str, f: impl FnOnce(StrSink) -> Status) -> Result<(), HardwareError> {
        let mut err = self.err.borrow_mut();
        self.handle
            .call(op, &mut err, f)
            .map_err(|f| match f.status {
                abi::STATUS_UNSUPPORTED => HardwareError::Unsupported(f.message),
                abi::STATUS_ERROR => HardwareError::Other(f.message),
                // A device fault or a panic: the engine must stop safely.
                _ => HardwareError::Fault(f.message),
            })
    }
}

impl Drop for DynHardware {
    fn drop(&mut self) {
        self.handle.destroy(self.vtable.destroy);
    }
}

impl Hardware for DynHardware {
    fn describe(&self) -> HardwareInfo {
        self.info.clone()
    }

    fn open(&mut self) -> Result<(), HardwareError> {
        let instance = self.handle.instance;
        let open = self.vtable.open;
        // SAFETY: a live instance and a valid sink.
        self.call("open", |e| unsafe { open(instance, e) })
    }

    fn close(&mut self) -> Result<(), HardwareError> {
        let instance = self.handle.instance;
        let close = self.vtable.close;
        // SAFETY: a live instance and a valid sink.
        self.call("close", |e| unsafe { close(instance, e) })
    }

    fn set_gains(&mut self, gains: &Gains) -> Result<(), HardwareError> {
        let json = serde_json::to_string(gains).map_err(|e| HardwareError::Other(e.to_string()))?;
        let instance = self.handle.instance;
        let set_gains = self.vtable.set_gains;
        // SAFETY: a live instance, a valid string and sink.
        self.call("set_gains", |e| unsafe {
            set_gains(instance, FfiStr::new(&json), e)
        })
    }

    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        let instance = self.handle.instance;
        let write_goals = self.vtable.write_goals;
        // SAFETY: a live instance; `goals` is valid for the call.
        self.call("write_goals", |e| unsafe {
            write_goals(instance, goals.as_ptr(), goals.len(), e)
        })
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        let mut count = 0usize;
        let instance = self.handle.instance;
        let read_states = self.vtable.read_states;
        let (ptr, capacity) = (states.as_mut_ptr(), states.len());
        // SAFETY: a live instance; `states` is a valid buffer for the call.
        self.call("read_states", |e| unsafe {
            read_states(instance, ptr, capacity, &mut count, e)
        })?;
        Ok(count.min(capacity))
    }

    fn read_audio(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        let (mut count, mut rate) = (0usize, 0.0);
        let instance = self.handle.instance;
        let read_audio = self.vtable.read_audio;
        let (ptr, capacity) = (samples.as_mut_ptr(), samples.len());
        // SAFETY: a live instance; `samples` is a valid buffer for the call.
        self.call("read_audio", |e| unsafe {
            read_audio(instance, ptr, capacity, &mut count, &mut rate, e)
        })?;
        Ok((count.min(capacity), rate))
    }

    fn follow_plan(
        &mut self,
        goals: &[JointGoal],
        joints: usize,
        rate_hz: f64,
    ) -> Result<bool, HardwareError> {
        // A library built before the function was appended has a shorter vtable: it takes
        // the goals cycle by cycle.
        let offset = std::mem::offset_of!(abi::HardwareVTable, follow_plan);
        if (self.vtable.struct_size as usize) < offset + size_of::<usize>() {
            return Ok(false);
        }
        let mut accepted = 0u8;
        let instance = self.handle.instance;
        // SAFETY: the plugin's vtable is long enough to hold the field (checked above); read
        // through a raw pointer, as a field past an older vtable's end must never be touched.
        let follow_plan =
            unsafe { std::ptr::addr_of!((*std::ptr::from_ref(self.vtable)).follow_plan).read() };
        // SAFETY: a live instance; `goals` is valid for the call; the vtable holds the function.
        self.call("follow_plan", |e| unsafe {
            follow_plan(
                instance,
                goals.as_ptr(),
                goals.len(),
                joints,
                rate_hz,
                &mut accepted,
                e,
            )
        })?;
        Ok(accepted != 0)
    }
}
