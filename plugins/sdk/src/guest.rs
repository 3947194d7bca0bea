//! The plugin side of the ABI: `extern "C"` shims that wrap a plugin's Rust trait
//! implementation, and the [`export_plugin!`](crate::export_plugin) macro that exports them.
//!
//! Every shim catches panics (a panic escaping an `extern "C"` function aborts the process) and
//! turns them into [`STATUS_PANICKED`] with the panic message in the error sink; the host then
//! poisons the instance. Errors become [`STATUS_ERROR`] (or a more precise status) with their
//! message. Plugin authors never call these directly.

use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::OnceLock;

use serde::de::DeserializeOwned;

use crate::abi::*;
use crate::{
    ConfigKey, Gains, Hardware, HardwareError, IdentifiedModel, Instrument, InstrumentCommand,
    InstrumentError, NoteRequest, PluginError, Tuner,
};

/// An instrument that can be built from its rig configuration.
pub trait InstrumentPlugin: Instrument + Sized + 'static {
    /// The name a rig file uses for it.
    const NAME: &'static str;
    /// Usually `env!("CARGO_PKG_VERSION")`.
    const VERSION: &'static str;
    /// Its configuration table; use `#[serde(deny_unknown_fields)]`.
    type Config: DeserializeOwned;
    fn new(config: Self::Config) -> Result<Self, PluginError>;
    /// The keys `Config` accepts, for `servoscore plugins check` (docs/plugins.md §3); `None`
    /// (the default) when not declared.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        None
    }
}

/// A controller tuner that can be built from its rig configuration.
pub trait TunerPlugin: Tuner + Sized + 'static {
    const NAME: &'static str;
    const VERSION: &'static str;
    type Config: DeserializeOwned;
    fn new(config: Self::Config) -> Result<Self, PluginError>;
    /// The keys `Config` accepts, for `servoscore plugins check` (docs/plugins.md §3); `None`
    /// (the default) when not declared.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        None
    }
}

/// A hardware driver that can be built from its rig configuration.
pub trait HardwarePlugin: Hardware + Sized + 'static {
    const NAME: &'static str;
    const VERSION: &'static str;
    type Config: DeserializeOwned;
    fn new(config: Self::Config) -> Result<Self, PluginError>;
    /// The keys `Config` accepts, for `servoscore plugins check` (docs/plugins.md §3); `None`
    /// (the default) when not declared.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        None
    }
}

/// This SDK's version, reported by every plugin built with it (informational only).
pub const SDK_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Parses a plugin's configuration from the TOML text of its rig table. Built-in and dynamic
/// plugins go through this same function, so they accept exactly the same configurations.
pub fn parse_config<T: DeserializeOwned>(text: &str) -> Result<T, PluginError> {
    toml::from_str(text).map_err(|e| PluginError(format!("configuration: {}", e.message().trim())))
}

fn write(sink: StrSink, text: &str) {
    // SAFETY: the host passed a valid sink for the duration of this call.
    unsafe { (sink.write)(sink.ctx, FfiStr::new(text)) }
}

/// The text of a panic payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Runs `f`, turning its error or panic into a status and a message in `err`.
pub fn guard(err: StrSink, f: impl FnOnce() -> Result<(), (Status, String)>) -> Status {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err((status, message))) => {
            write(err, &message);
            status
        }
        Err(payload) => {
            let text = catch_unwind(AssertUnwindSafe(|| panic_text(&*payload)))
                .unwrap_or_else(|_| "a panic".to_string());
            // Dropping a payload can panic again; leaking it is safer.
            std::mem::forget(payload);
            write(err, &format!("the plugin panicked: {text}"));
            STATUS_PANICKED
        }
    }
}

fn error(e: impl std::fmt::Display) -> (Status, String) {
    (STATUS_ERROR, e.to_string())
}

/// # Safety
/// `config` must be a valid [`FfiStr`].
unsafe fn config_text<'a>(config: FfiStr) -> Result<&'a str, (Status, String)> {
    // SAFETY: forwarded from the caller.
    unsafe { config.as_str() }.map_err(|_| error("configuration: not UTF-8"))
}

/// # Safety
/// `instance` must come from the same kind's `create` for `T` and not be destroyed.
unsafe fn instance<'a, T>(instance: Instance) -> &'a mut T {
    // SAFETY: forwarded from the caller.
    unsafe { &mut *(instance as *mut T) }
}

fn to_json<T: serde::Serialize>(value: &T) -> Result<String, (Status, String)> {
    serde_json::to_string(value).map_err(error)
}

fn from_json<T: DeserializeOwned>(text: FfiStr) -> Result<T, (Status, String)> {
    // SAFETY: the host passes a valid string for the call.
    let text = unsafe { text.as_str() }.map_err(|_| error("argument: not UTF-8"))?;
    serde_json::from_str(text).map_err(error)
}

// ---------------------------------------------------------------- init and logging

static HOST: OnceLock<HostApi> = OnceLock::new();

/// This library's plugin name, for its log lines (set by the entry point).
static PLUGIN_NAME: OnceLock<&'static str> = OnceLock::new();

/// Remembers the plugin's name; called by the entry point that
/// [`export_plugin!`](crate::export_plugin) writes.
pub fn remember_name(name: &'static str) {
    let _ = PLUGIN_NAME.set(name);
}

struct HostLogger;

impl log::Log for HostLogger {
    fn enabled(&self, metadata: &log::Metadata<'_>) -> bool {
        HOST.get()
            .is_some_and(|h| (metadata.level() as u32) <= h.max_log_level)
    }

    fn log(&self, record: &log::Record<'_>) {
        if let Some(host) = HOST.get().filter(|_| self.enabled(record.metadata())) {
            let message = record.args().to_string();
            // The target says which plugin speaks: `xylophone/servoscore_example_xylophone`.
            let target = format!(
                "{}/{}",
                PLUGIN_NAME.get().unwrap_or(&"plugin"),
                record.target()
            );
            // SAFETY: the host's log function is valid for the life of the process.
            unsafe {
                (host.log)(
                    record.level() as u32,
                    FfiStr::new(&target),
                    FfiStr::new(&message),
                )
            }
        }
    }

    fn flush(&self) {}
}

static LOGGER: HostLogger = HostLogger;

/// The descriptor's `init`: remembers the host, forwards `log` records and panic messages to
/// the host's log. Idempotent. Thread rule: `[setup]`.
///
/// # Safety
/// `host` must point to a valid [`HostApi`] that lives as long as the process.
pub unsafe extern "C" fn init(host: *const HostApi) -> Status {
    let result = catch_unwind(|| {
        if host.is_null() {
            return STATUS_ERROR;
        }
        // SAFETY: checked non-null; the caller guarantees validity.
        let api = unsafe { *host };
        if api.abi_version != ABI_VERSION {
            return STATUS_ERROR;
        }
        if HOST.set(api).is_ok() {
            if log::set_logger(&LOGGER).is_ok() {
                log::set_max_level(match api.max_log_level {
                    0 => log::LevelFilter::Off,
                    LOG_ERROR => log::LevelFilter::Error,
                    LOG_WARN => log::LevelFilter::Warn,
                    LOG_INFO => log::LevelFilter::Info,
                    LOG_DEBUG => log::LevelFilter::Debug,
                    _ => log::LevelFilter::Trace,
                });
            }
            // The library has its own copy of std: without this its panics would print to
            // stderr from an anonymous thread instead of reaching the engine's log.
            std::panic::set_hook(Box::new(|info| {
                log::error!(target: "panic", "{info}");
            }));
        }
        STATUS_OK
    });
    result.unwrap_or(STATUS_PANICKED)
}

unsafe extern "C" fn destroy<T>(instance: Instance) {
    if instance.is_null() {
        return;
    }
    let boxed = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: `instance` came from `Box::into_raw` in `create` for this `T`.
        drop(unsafe { Box::from_raw(instance as *mut T) })
    }));
    if let Err(payload) = boxed {
        std::mem::forget(payload);
    }
}

/// The body of every kind's `create`: parse the configuration, build, hand out the instance.
///
/// # Safety
/// `config` must be a valid string and `out` a valid place for the instance pointer.
unsafe fn create_instance<C: DeserializeOwned, T>(
    config: FfiStr,
    out: *mut Instance,
    err: StrSink,
    new: impl FnOnce(C) -> Result<T, PluginError>,
) -> Status {
    guard(err, || {
        // SAFETY: forwarded from the caller.
        let text = unsafe { config_text(config) }?;
        let config = parse_config::<C>(text).map_err(error)?;
        store(out, new(config).map_err(error)?);
        Ok(())
    })
}

/// The body of every kind's `describe`: the description as JSON into `out`.
fn describe_into<D: serde::Serialize>(
    out: StrSink,
    description: &D,
) -> Result<(), (Status, String)> {
    write(out, &to_json(description)?);
    Ok(())
}

fn store<T>(out: *mut Instance, value: T) {
    // SAFETY: the host passes a valid place for the instance pointer.
    unsafe { *out = Box::into_raw(Box::new(value)) as *mut c_void }
}

// ---------------------------------------------------------------- instrument

mod instrument_shims {
    use super::*;

    pub unsafe extern "C" fn create<T: InstrumentPlugin>(
        config: FfiStr,
        out: *mut Instance,
        err: StrSink,
    ) -> Status {
        // SAFETY: forwarded from the host.
        unsafe { create_instance(config, out, err, T::new) }
    }

    pub unsafe extern "C" fn describe<T: InstrumentPlugin>(
        this: Instance,
        out: StrSink,
        err: StrSink,
    ) -> Status {
        // SAFETY: the host passes an instance of `T`.
        guard(err, || {
            describe_into(out, &unsafe { instance::<T>(this) }.describe())
        })
    }

    pub unsafe extern "C" fn press_target<T: InstrumentPlugin>(
        this: Instance,
        note: *const NoteRequestC,
        out: *mut PressTargetC,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes valid pointers for the call.
            let (this, note) = unsafe { (instance::<T>(this), *note) };
            let request = NoteRequest {
                hz: note.hz,
                midi: note.midi,
                velocity: note.velocity.min(127) as u8,
                articulation: crate::Articulation(note.articulation),
            };
            match this.press_target(&request) {
                Ok(t) => {
                    // SAFETY: as above.
                    unsafe {
                        *out = PressTargetC {
                            position_mm: t.position_mm,
                            depth_mm: t.depth_mm,
                        }
                    };
                    Ok(())
                }
                Err(e @ InstrumentError::OutOfRange { .. }) => {
                    Err((STATUS_OUT_OF_RANGE, e.to_string()))
                }
                Err(e) => Err(error(e)),
            }
        })
    }

    pub unsafe extern "C" fn pitch_at<T: InstrumentPlugin>(
        this: Instance,
        position_mm: f64,
        out_hz: *mut f64,
        found: *mut u32,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes an instance of `T` and valid out pointers.
            let pitch = unsafe { instance::<T>(this) }.pitch_at(position_mm);
            unsafe {
                *found = u32::from(pitch.is_some());
                *out_hz = pitch.unwrap_or(0.0);
            }
            Ok(())
        })
    }

    pub unsafe extern "C" fn timing<T: InstrumentPlugin>(
        this: Instance,
        out: *mut TimingC,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes an instance of `T` and a valid out pointer.
            let t = unsafe { instance::<T>(this) }.timing();
            unsafe {
                *out = TimingC {
                    approach_s: t.approach_s,
                    min_lift_s: t.min_lift_s,
                    legato_glide_s: t.legato_glide_s,
                }
            };
            Ok(())
        })
    }

    pub unsafe extern "C" fn apply_command<T: InstrumentPlugin>(
        this: Instance,
        command: FfiStr,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            let command: InstrumentCommand = from_json(command)?;
            // SAFETY: the host passes an instance of `T`.
            unsafe { instance::<T>(this) }
                .apply_command(&command)
                .map_err(error)
        })
    }
}

/// The vtable of instrument `T`.
pub const fn instrument_vtable<T: InstrumentPlugin>() -> InstrumentVTable {
    InstrumentVTable {
        struct_size: size_of::<InstrumentVTable>() as u32,
        create: instrument_shims::create::<T>,
        destroy: destroy::<T>,
        describe: instrument_shims::describe::<T>,
        press_target: instrument_shims::press_target::<T>,
        pitch_at: instrument_shims::pitch_at::<T>,
        timing: instrument_shims::timing::<T>,
        apply_command: instrument_shims::apply_command::<T>,
    }
}

// ---------------------------------------------------------------- tuner

mod tuner_shims {
    use super::*;

    pub unsafe extern "C" fn create<T: TunerPlugin>(
        config: FfiStr,
        out: *mut Instance,
        err: StrSink,
    ) -> Status {
        // SAFETY: forwarded from the host.
        unsafe { create_instance(config, out, err, T::new) }
    }

    pub unsafe extern "C" fn describe<T: TunerPlugin>(
        this: Instance,
        out: StrSink,
        err: StrSink,
    ) -> Status {
        // SAFETY: the host passes an instance of `T`.
        guard(err, || {
            describe_into(out, &unsafe { instance::<T>(this) }.describe())
        })
    }

    pub unsafe extern "C" fn compute_gains<T: TunerPlugin>(
        this: Instance,
        model: FfiStr,
        out: StrSink,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            let model: IdentifiedModel = from_json(model)?;
            // SAFETY: the host passes an instance of `T`.
            let gains = unsafe { instance::<T>(this) }
                .compute_gains(&model)
                .map_err(error)?;
            write(out, &to_json(&gains)?);
            Ok(())
        })
    }
}

/// The vtable of tuner `T`.
pub const fn tuner_vtable<T: TunerPlugin>() -> TunerVTable {
    TunerVTable {
        struct_size: size_of::<TunerVTable>() as u32,
        create: tuner_shims::create::<T>,
        destroy: destroy::<T>,
        describe: tuner_shims::describe::<T>,
        compute_gains: tuner_shims::compute_gains::<T>,
    }
}

// ---------------------------------------------------------------- hardware

fn hardware_error(e: HardwareError) -> (Status, String) {
    let status = match e {
        HardwareError::Fault(_) => STATUS_DEVICE_FAULT,
        HardwareError::Unsupported(_) => STATUS_UNSUPPORTED,
        HardwareError::Other(_) => STATUS_ERROR,
    };
    (status, e.to_string())
}

mod hardware_shims {
    use super::*;

    pub unsafe extern "C" fn create<T: HardwarePlugin>(
        config: FfiStr,
        out: *mut Instance,
        err: StrSink,
    ) -> Status {
        // SAFETY: forwarded from the host.
        unsafe { create_instance(config, out, err, T::new) }
    }

    pub unsafe extern "C" fn describe<T: HardwarePlugin>(
        this: Instance,
        out: StrSink,
        err: StrSink,
    ) -> Status {
        // SAFETY: the host passes an instance of `T`.
        guard(err, || {
            describe_into(out, &unsafe { instance::<T>(this) }.describe())
        })
    }

    pub unsafe extern "C" fn open<T: HardwarePlugin>(this: Instance, err: StrSink) -> Status {
        // SAFETY: the host passes an instance of `T`.
        guard(err, || {
            unsafe { instance::<T>(this) }
                .open()
                .map_err(hardware_error)
        })
    }

    pub unsafe extern "C" fn close<T: HardwarePlugin>(this: Instance, err: StrSink) -> Status {
        // SAFETY: the host passes an instance of `T`.
        guard(err, || {
            unsafe { instance::<T>(this) }
                .close()
                .map_err(hardware_error)
        })
    }

    pub unsafe extern "C" fn set_gains<T: HardwarePlugin>(
        this: Instance,
        gains: FfiStr,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            let gains: Gains = from_json(gains)?;
            // SAFETY: the host passes an instance of `T`.
            unsafe { instance::<T>(this) }
                .set_gains(&gains)
                .map_err(hardware_error)
        })
    }

    pub unsafe extern "C" fn write_goals<T: HardwarePlugin>(
        this: Instance,
        goals: *const JointGoal,
        count: usize,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes `count` goals in a host-owned buffer.
            let goals = unsafe { slice_or_empty(goals, count) };
            unsafe { instance::<T>(this) }
                .write_goals(goals)
                .map_err(hardware_error)
        })
    }

    pub unsafe extern "C" fn read_states<T: HardwarePlugin>(
        this: Instance,
        states: *mut JointState,
        capacity: usize,
        count: *mut usize,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes a buffer of `capacity` states and a valid `count`.
            let buffer = unsafe { slice_mut_or_empty(states, capacity) };
            let n = unsafe { instance::<T>(this) }
                .read_states(buffer)
                .map_err(hardware_error)?;
            unsafe { *count = n.min(capacity) };
            Ok(())
        })
    }

    pub unsafe extern "C" fn read_audio<T: HardwarePlugin>(
        this: Instance,
        samples: *mut f32,
        capacity: usize,
        count: *mut usize,
        sample_rate_hz: *mut f64,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes a buffer of `capacity` samples and valid out pointers.
            let buffer = unsafe { slice_mut_or_empty(samples, capacity) };
            let (n, rate) = unsafe { instance::<T>(this) }
                .read_audio(buffer)
                .map_err(hardware_error)?;
            unsafe {
                *count = n.min(capacity);
                *sample_rate_hz = rate;
            }
            Ok(())
        })
    }

    pub unsafe extern "C" fn follow_plan<T: HardwarePlugin>(
        this: Instance,
        goals: *const JointGoal,
        count: usize,
        joints: usize,
        rate_hz: f64,
        accepted: *mut u8,
        err: StrSink,
    ) -> Status {
        guard(err, || {
            // SAFETY: the host passes `count` goals in a host-owned buffer.
            let goals = unsafe { slice_or_empty(goals, count) };
            let followed = unsafe { instance::<T>(this) }
                .follow_plan(goals, joints, rate_hz)
                .map_err(hardware_error)?;
            // SAFETY: the host passes a valid out pointer.
            unsafe { *accepted = u8::from(followed) };
            Ok(())
        })
    }

    /// # Safety
    /// A non-null `ptr` must point to `len` valid elements.
    unsafe fn slice_or_empty<'a, E>(ptr: *const E, len: usize) -> &'a [E] {
        if ptr.is_null() || len == 0 {
            &[]
        } else {
            // SAFETY: forwarded from the caller.
            unsafe { std::slice::from_raw_parts(ptr, len) }
        }
    }

    /// # Safety
    /// A non-null `ptr` must point to `len` valid, writable elements.
    unsafe fn slice_mut_or_empty<'a, E>(ptr: *mut E, len: usize) -> &'a mut [E] {
        if ptr.is_null() || len == 0 {
            &mut []
        } else {
            // SAFETY: forwarded from the caller.
            unsafe { std::slice::from_raw_parts_mut(ptr, len) }
        }
    }
}

/// The vtable of hardware `T`.
pub const fn hardware_vtable<T: HardwarePlugin>() -> HardwareVTable {
    HardwareVTable {
        struct_size: size_of::<HardwareVTable>() as u32,
        create: hardware_shims::create::<T>,
        destroy: destroy::<T>,
        describe: hardware_shims::describe::<T>,
        open: hardware_shims::open::<T>,
        close: hardware_shims::close::<T>,
        set_gains: hardware_shims::set_gains::<T>,
        write_goals: hardware_shims::write_goals::<T>,
        read_states: hardware_shims::read_states::<T>,
        read_audio: hardware_shims::read_audio::<T>,
        follow_plan: hardware_shims::follow_plan::<T>,
    }
}

/// The descriptor's `config_schema` for a plugin whose schema is `schema` (the construction
/// trait's `config_schema`, passed as a function so that one shim serves the three kinds).
pub fn write_config_schema(
    out: StrSink,
    err: StrSink,
    schema: impl FnOnce() -> Option<Vec<ConfigKey>>,
) -> Status {
    guard(err, || match schema() {
        Some(keys) => describe_into(out, &keys),
        None => Err((
            STATUS_UNSUPPORTED,
            "no configuration schema declared".into(),
        )),
    })
}

/// The `config_schema` shim of instrument `T`.
///
/// # Safety
/// `out` and `err` must be valid sinks for the call.
pub unsafe extern "C" fn instrument_config_schema<T: InstrumentPlugin>(
    out: StrSink,
    err: StrSink,
) -> Status {
    write_config_schema(out, err, T::config_schema)
}

/// The `config_schema` shim of tuner `T`.
///
/// # Safety
/// `out` and `err` must be valid sinks for the call.
pub unsafe extern "C" fn tuner_config_schema<T: TunerPlugin>(out: StrSink, err: StrSink) -> Status {
    write_config_schema(out, err, T::config_schema)
}

/// The `config_schema` shim of hardware `T`.
///
/// # Safety
/// `out` and `err` must be valid sinks for the call.
pub unsafe extern "C" fn hardware_config_schema<T: HardwarePlugin>(
    out: StrSink,
    err: StrSink,
) -> Status {
    write_config_schema(out, err, T::config_schema)
}

/// A [`PluginDescriptor`] for a kind and vtable, with this crate's SDK version. Used by
/// [`export_plugin!`](crate::export_plugin); `panic_unwind` is passed in because it must be
/// evaluated in the plugin's crate, not here.
pub const fn descriptor(
    kind: u32,
    name: &'static str,
    version: &'static str,
    panic_unwind: bool,
    vtable: *const c_void,
) -> PluginDescriptor {
    PluginDescriptor {
        abi_version: ABI_VERSION,
        struct_size: size_of::<PluginDescriptor>() as u32,
        kind,
        panic_unwind: panic_unwind as u32,
        name: FfiStr {
            ptr: name.as_ptr(),
            len: name.len(),
        },
        plugin_version: FfiStr {
            ptr: version.as_ptr(),
            len: version.len(),
        },
        sdk_version: FfiStr {
            ptr: SDK_VERSION.as_ptr(),
            len: SDK_VERSION.len(),
        },
        init,
        vtable,
        config_schema: None,
    }
}

/// `descriptor` with its `config_schema` function (what [`export_plugin!`](crate::export_plugin)
/// exports).
pub const fn with_config_schema(
    descriptor: PluginDescriptor,
    schema: ConfigSchemaFn,
) -> PluginDescriptor {
    PluginDescriptor {
        config_schema: Some(schema),
        ..descriptor
    }
}

/// Exports a plugin from a `cdylib` crate, in one line:
///
/// ```ignore
/// servoscore_plugin_sdk::export_plugin!(instrument: Xylophone);
/// servoscore_plugin_sdk::export_plugin!(tuner: MyTuner);
/// servoscore_plugin_sdk::export_plugin!(hardware: MyRobot);
/// ```
///
/// Use it once per library, in the cdylib crate only (two linked crates exporting the same
/// symbol do not link).
#[macro_export]
macro_rules! export_plugin {
    (instrument: $t:ty) => {
        $crate::export_plugin!(@export $crate::abi::KIND_INSTRUMENT, $t,
            $crate::abi::InstrumentVTable, $crate::guest::instrument_vtable::<$t>(),
            $crate::guest::InstrumentPlugin, $crate::guest::instrument_config_schema::<$t>);
    };
    (tuner: $t:ty) => {
        $crate::export_plugin!(@export $crate::abi::KIND_TUNER, $t,
            $crate::abi::TunerVTable, $crate::guest::tuner_vtable::<$t>(),
            $crate::guest::TunerPlugin, $crate::guest::tuner_config_schema::<$t>);
    };
    (hardware: $t:ty) => {
        $crate::export_plugin!(@export $crate::abi::KIND_HARDWARE, $t,
            $crate::abi::HardwareVTable, $crate::guest::hardware_vtable::<$t>(),
            $crate::guest::HardwarePlugin, $crate::guest::hardware_config_schema::<$t>);
    };
    (@export $kind:expr, $t:ty, $vt:ty, $vtable:expr, $plugin:path, $schema:expr) => {
        /// The servoscore plugin entry point.
        #[unsafe(no_mangle)]
        pub extern "C" fn servoscore_plugin_entry() -> *const $crate::abi::PluginDescriptor {
            $crate::guest::remember_name(<$t as $plugin>::NAME);
            static VTABLE: $vt = $vtable;
            static DESCRIPTOR: $crate::abi::PluginDescriptor = $crate::guest::with_config_schema(
                $crate::guest::descriptor(
                    $kind,
                    <$t as $plugin>::NAME,
                    <$t as $plugin>::VERSION,
                    cfg!(panic = "unwind"),
                    &VTABLE as *const $vt as *const ::std::ffi::c_void,
                ),
                $schema,
            );
            &DESCRIPTOR
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandSpec, InstrumentInfo, PressTarget, Timing};
    use serde::Deserialize;

    /// A toy keyboard: one key every 10 mm from MIDI 60.
    struct Keys {
        lowest: f64,
        keys: u32,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct KeysConfig {
        #[serde(default = "default_keys")]
        keys: u32,
    }

    fn default_keys() -> u32 {
        12
    }

    impl Instrument for Keys {
        fn describe(&self) -> InstrumentInfo {
            InstrumentInfo {
                name: "keys".into(),
                description: "a test keyboard".into(),
                min_hz: crate::pitch::midi_to_hz(self.lowest, 440.0),
                max_hz: crate::pitch::midi_to_hz(self.lowest + self.keys as f64 - 1.0, 440.0),
                articulations: vec![],
                commands: vec![CommandSpec {
                    name: "panic".into(),
                    params: vec![],
                    help: "panics".into(),
                }],
                calibration_source: "none".into(),
                calibration_nominal: true,
            }
        }
        fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
            let key = note.midi.round() - self.lowest;
            if key < 0.0 || key >= self.keys as f64 {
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
            Some(crate::pitch::midi_to_hz(
                self.lowest + (position_mm / 10.0).round(),
                440.0,
            ))
        }
        fn timing(&self) -> Timing {
            Timing {
                approach_s: 0.02,
                min_lift_s: 0.01,
                legato_glide_s: 0.0,
            }
        }
        fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
            if command.name == "panic" {
                panic!("deliberate panic in apply_command");
            }
            Err(InstrumentError::UnknownCommand {
                name: command.name.clone(),
            })
        }
    }

    impl InstrumentPlugin for Keys {
        const NAME: &'static str = "keys";
        const VERSION: &'static str = "1.0.0";
        type Config = KeysConfig;
        fn new(config: KeysConfig) -> Result<Self, PluginError> {
            Ok(Keys {
                lowest: 60.0,
                keys: config.keys,
            })
        }

        fn config_schema() -> Option<Vec<ConfigKey>> {
            Some(vec![
                ConfigKey::new("keys", "integer", "how many keys").with_default("12"),
            ])
        }
    }

    /// The same keyboard without a declared schema.
    struct Undeclared(Keys);

    impl Instrument for Undeclared {
        fn describe(&self) -> InstrumentInfo {
            self.0.describe()
        }
        fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
            self.0.press_target(note)
        }
        fn pitch_at(&self, position_mm: f64) -> Option<f64> {
            self.0.pitch_at(position_mm)
        }
        fn timing(&self) -> Timing {
            self.0.timing()
        }
        fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
            self.0.apply_command(command)
        }
    }

    impl InstrumentPlugin for Undeclared {
        const NAME: &'static str = "undeclared";
        const VERSION: &'static str = "1.0.0";
        type Config = KeysConfig;
        fn new(config: KeysConfig) -> Result<Self, PluginError> {
            Keys::new(config).map(Undeclared)
        }
    }

    unsafe extern "C" fn append(ctx: *mut c_void, text: FfiStr) {
        // SAFETY: the tests pass a `String` as the context and a valid string.
        unsafe { (*(ctx as *mut String)).push_str(text.as_str().unwrap()) }
    }

    fn sink(buffer: &mut String) -> StrSink {
        StrSink {
            ctx: buffer as *mut String as *mut c_void,
            write: append,
        }
    }

    fn create(vt: &InstrumentVTable, config: &str) -> Result<Instance, (Status, String)> {
        let mut err = String::new();
        let mut instance: Instance = std::ptr::null_mut();
        // SAFETY: valid config string, out pointer and sink.
        let status = unsafe { (vt.create)(FfiStr::new(config), &mut instance, sink(&mut err)) };
        if status == STATUS_OK {
            Ok(instance)
        } else {
            Err((status, err))
        }
    }

    #[test]
    fn instrument_through_the_vtable() {
        static VT: InstrumentVTable = instrument_vtable::<Keys>();
        let instance = create(&VT, "keys = 24").unwrap();
        let (mut out, mut err) = (String::new(), String::new());
        // SAFETY: a live instance and valid sinks.
        let status = unsafe { (VT.describe)(instance, sink(&mut out), sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "{err}");
        let info: InstrumentInfo = serde_json::from_str(&out).unwrap();
        assert_eq!(info.name, "keys");

        let note = NoteRequestC {
            hz: 329.63,
            midi: 64.0,
            velocity: 80,
            articulation: 0,
        };
        let mut target = PressTargetC::default();
        // SAFETY: as above.
        let status = unsafe { (VT.press_target)(instance, &note, &mut target, sink(&mut err)) };
        assert_eq!(status, STATUS_OK);
        assert_eq!(target.position_mm, 40.0);

        let low = NoteRequestC { midi: 40.0, ..note };
        // SAFETY: as above.
        let status = unsafe { (VT.press_target)(instance, &low, &mut target, sink(&mut err)) };
        assert_eq!(status, STATUS_OUT_OF_RANGE);
        assert!(err.contains("outside the playable range"), "{err}");
        // SAFETY: the instance came from `create` and is not used again.
        unsafe { (VT.destroy)(instance) };
    }

    #[test]
    fn unknown_config_key_is_an_error_naming_it() {
        static VT: InstrumentVTable = instrument_vtable::<Keys>();
        let (status, message) = create(&VT, "colour = \"red\"").unwrap_err();
        assert_eq!(status, STATUS_ERROR);
        assert!(message.contains("unknown field `colour`"), "{message}");
    }

    #[test]
    fn a_panic_becomes_a_status_not_an_abort() {
        static VT: InstrumentVTable = instrument_vtable::<Keys>();
        let instance = create(&VT, "").unwrap();
        let command = serde_json::to_string(&InstrumentCommand {
            name: "panic".into(),
            args: vec![],
        })
        .unwrap();
        let mut err = String::new();
        // SAFETY: a live instance, a valid string and sink.
        let status = unsafe { (VT.apply_command)(instance, FfiStr::new(&command), sink(&mut err)) };
        assert_eq!(status, STATUS_PANICKED);
        assert!(err.contains("deliberate panic in apply_command"), "{err}");
        // SAFETY: as above.
        unsafe { (VT.destroy)(instance) };
    }

    #[test]
    fn the_schema_shim_writes_the_declared_keys_or_says_unsupported() {
        let (mut out, mut err) = (String::new(), String::new());
        // SAFETY: valid sinks.
        let status = unsafe { instrument_config_schema::<Keys>(sink(&mut out), sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "{err}");
        let keys: Vec<ConfigKey> = serde_json::from_str(&out).unwrap();
        assert_eq!(keys, Keys::config_schema().unwrap());
        assert_eq!(keys[0].default.as_deref(), Some("12"));
        let (mut out, mut err) = (String::new(), String::new());
        // SAFETY: valid sinks.
        let status =
            unsafe { instrument_config_schema::<Undeclared>(sink(&mut out), sink(&mut err)) };
        assert_eq!(status, STATUS_UNSUPPORTED);
        assert!(out.is_empty());
        // What export_plugin! exports: the schema after the base descriptor.
        static VT: InstrumentVTable = instrument_vtable::<Keys>();
        let d = with_config_schema(
            descriptor(
                KIND_INSTRUMENT,
                "keys",
                "1.0.0",
                true,
                &VT as *const _ as *const c_void,
            ),
            instrument_config_schema::<Keys>,
        );
        assert!(d.config_schema.is_some());
        assert!(d.struct_size as usize > DESCRIPTOR_BASE_SIZE);
    }

    #[test]
    fn descriptor_carries_the_abi_version_first() {
        static VT: InstrumentVTable = instrument_vtable::<Keys>();
        let d = descriptor(
            KIND_INSTRUMENT,
            "keys",
            "1.0.0",
            cfg!(panic = "unwind"),
            &VT as *const _ as *const c_void,
        );
        assert_eq!(d.abi_version, ABI_VERSION);
        assert_eq!(d.struct_size as usize, size_of::<PluginDescriptor>());
        assert_eq!(d.panic_unwind, 1);
        // SAFETY: the name is a 'static str.
        assert_eq!(unsafe { d.name.as_str() }.unwrap(), "keys");
    }
}
