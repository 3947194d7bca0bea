//! The frozen C ABI between the engine and a plugin library.
//!
//! Only these `#[repr(C)]` types and `extern "C"` function pointers cross a library boundary:
//! Rust types (traits, `String`, `Vec`, `Result`) are not stable between separately compiled
//! libraries. Rules, in the order the host applies them:
//!
//! 1. The library exports one symbol, [`ENTRY_SYMBOL`], an [`EntryFn`] returning a pointer to a
//!    static [`PluginDescriptor`].
//! 2. The host reads **only** [`PluginDescriptor::abi_version`] (always the first field) and
//!    refuses anything but [`ABI_VERSION`] before it reads further.
//! 3. It then checks `struct_size` (fields are only ever appended), `kind`, and `panic_unwind`
//!    (a plugin built with `panic = "abort"` is refused: one panic would kill the engine).
//! 4. It calls `init` once with the [`HostApi`], then uses the kind's vtable. Every vtable starts
//!    with its own `struct_size`; a function appended later is called only when the plugin's
//!    vtable is long enough to hold it.
//!
//! Ownership: strings passed to a plugin are borrowed for the length of the call
//! ([`FfiStr`]); text coming back is written into a host-owned [`StrSink`] and copied there;
//! instances are destroyed by the plugin's own `destroy`; control-loop data lives in host-owned
//! arrays of plain structs, so the control loop allocates nothing.
//!
//! Versioning: appending a field or a function keeps [`ABI_VERSION`]; changing or removing one
//! bumps it. The engine's and the SDK's release numbers are unrelated to it.
//!
//! Every size and offset below is asserted at compile time, so an edit that changes the layout
//! does not build.

use std::ffi::{CStr, c_void};
use std::mem::{offset_of, size_of};

/// The ABI this SDK speaks. Bumped only by a breaking change of a type in this module.
pub const ABI_VERSION: u32 = 1;

/// The name of the one exported symbol.
pub const ENTRY_SYMBOL: &CStr = c"servoscore_plugin_entry";

/// The exported entry point: returns the library's static descriptor. Thread rule: `[setup]`,
/// called once per load, from one thread.
pub type EntryFn = unsafe extern "C" fn() -> *const PluginDescriptor;

/// Status codes every ABI function returns.
pub type Status = i32;
pub const STATUS_OK: Status = 0;
/// Failed; the message is in the error sink.
pub const STATUS_ERROR: Status = 1;
/// The plugin panicked (caught at the boundary); the instance is poisoned.
pub const STATUS_PANICKED: Status = 2;
/// The plugin does not implement this function.
pub const STATUS_UNSUPPORTED: Status = 3;
/// Hardware: the device reported a fault; the engine goes to a safe stop.
pub const STATUS_DEVICE_FAULT: Status = 4;
/// Instrument: the pitch is outside the playable range.
pub const STATUS_OUT_OF_RANGE: Status = 5;

/// Plugin kinds (a `u32`, never a Rust enum, so that an unknown value can be refused safely).
pub const KIND_INSTRUMENT: u32 = 1;
pub const KIND_TUNER: u32 = 2;
pub const KIND_HARDWARE: u32 = 3;

/// Log levels of [`HostApi::log`] (the `log` crate's order).
pub const LOG_ERROR: u32 = 1;
pub const LOG_WARN: u32 = 2;
pub const LOG_INFO: u32 = 3;
pub const LOG_DEBUG: u32 = 4;
pub const LOG_TRACE: u32 = 5;

/// A borrowed UTF-8 string: valid for the duration of the call it is passed to.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct FfiStr {
    pub ptr: *const u8,
    pub len: usize,
}

impl FfiStr {
    /// Borrows `text` (the result must not outlive it).
    pub fn new(text: &str) -> FfiStr {
        FfiStr {
            ptr: text.as_ptr(),
            len: text.len(),
        }
    }

    /// The empty string.
    pub const EMPTY: FfiStr = FfiStr {
        ptr: std::ptr::NonNull::<u8>::dangling().as_ptr(),
        len: 0,
    };

    /// Reads the string back.
    ///
    /// # Safety
    /// `ptr` must point to `len` readable bytes for the lifetime `'a`.
    pub unsafe fn as_str<'a>(self) -> Result<&'a str, std::str::Utf8Error> {
        if self.len == 0 {
            return Ok("");
        }
        // SAFETY: the caller guarantees the bytes are readable for 'a.
        let bytes = unsafe { std::slice::from_raw_parts(self.ptr, self.len) };
        std::str::from_utf8(bytes)
    }
}

/// A host-owned place for the plugin to write text into (errors, JSON). `write` may be called
/// several times; the host appends. Thread rule: called only during the call it was passed to.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct StrSink {
    pub ctx: *mut c_void,
    pub write: unsafe extern "C" fn(ctx: *mut c_void, text: FfiStr),
}

/// What the host offers a plugin, passed to `init`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HostApi {
    pub abi_version: u32,
    pub struct_size: u32,
    /// The most verbose level the host wants (`LOG_*`).
    pub max_log_level: u32,
    /// Sends one log line to the engine's log, under the plugin's name. Thread rule: `[any]`.
    pub log: unsafe extern "C" fn(level: u32, target: FfiStr, message: FfiStr),
}

/// The static description every plugin library exports.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct PluginDescriptor {
    /// FIRST FIELD, FOREVER: the host reads it before anything else.
    pub abi_version: u32,
    /// `size_of::<PluginDescriptor>()` as the plugin was built; fields are only appended.
    pub struct_size: u32,
    /// `KIND_*`.
    pub kind: u32,
    /// 1 when the plugin was built with `panic = "unwind"` (evaluated in the plugin crate).
    pub panic_unwind: u32,
    /// `'static` strings.
    pub name: FfiStr,
    pub plugin_version: FfiStr,
    pub sdk_version: FfiStr,
    /// Called once after the checks. Idempotent. Thread rule: `[setup]`.
    pub init: unsafe extern "C" fn(host: *const HostApi) -> Status,
    /// Points to an [`InstrumentVTable`], [`TunerVTable`] or [`HardwareVTable`] per `kind`.
    pub vtable: *const c_void,
    /// Appended after ABI 1's first release (a descriptor of [`DESCRIPTOR_BASE_SIZE`] bytes
    /// lacks it, and the host reads it only when `struct_size` covers it): writes the
    /// configuration keys the plugin declares, JSON of `Vec<`[`crate::ConfigKey`]`>`, into `out`.
    /// `None`, or [`STATUS_UNSUPPORTED`], when the plugin declares none. Needs no instance.
    /// Thread rule: `[setup]`.
    pub config_schema: Option<ConfigSchemaFn>,
}

/// The descriptor's size in the first release of ABI 1, before `config_schema`: the smallest
/// descriptor the host accepts. Fields after it are optional and probed by `struct_size`.
pub const DESCRIPTOR_BASE_SIZE: usize = 80;

/// [`PluginDescriptor::config_schema`].
pub type ConfigSchemaFn = unsafe extern "C" fn(out: StrSink, err: StrSink) -> Status;

// SAFETY: the descriptor is immutable static data; its pointers refer to 'static data.
unsafe impl Sync for PluginDescriptor {}

/// An opaque plugin instance.
pub type Instance = *mut c_void;

/// Creates an instance from its configuration (the plugin's TOML table as text). Thread rule:
/// `[setup]`.
pub type CreateFn =
    unsafe extern "C" fn(config_toml: FfiStr, out: *mut Instance, err: StrSink) -> Status;
/// Destroys an instance created by the same library. Thread rule: `[setup]`.
pub type DestroyFn = unsafe extern "C" fn(instance: Instance);
/// Writes the instance's description as JSON into `out`. Thread rule: `[any]`, not concurrently
/// with another call on the same instance.
pub type DescribeFn =
    unsafe extern "C" fn(instance: Instance, out: StrSink, err: StrSink) -> Status;

// ---------------------------------------------------------------- instrument

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoteRequestC {
    pub hz: f64,
    pub midi: f64,
    pub velocity: u32,
    /// [`crate::Articulation`] bits.
    pub articulation: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PressTargetC {
    pub position_mm: f64,
    pub depth_mm: f64,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TimingC {
    pub approach_s: f64,
    pub min_lift_s: f64,
    pub legato_glide_s: f64,
}

/// The instrument kind's functions. Thread rule for all: `[compile]`, one call at a time per
/// instance.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct InstrumentVTable {
    pub struct_size: u32,
    pub create: CreateFn,
    pub destroy: DestroyFn,
    /// JSON of [`crate::InstrumentInfo`].
    pub describe: DescribeFn,
    /// `STATUS_OUT_OF_RANGE` for a pitch it cannot play.
    pub press_target: unsafe extern "C" fn(
        instance: Instance,
        note: *const NoteRequestC,
        out: *mut PressTargetC,
        err: StrSink,
    ) -> Status,
    /// Sets `*found` to 1 and `*out_hz` when a note sounds at `position_mm`, else `*found = 0`.
    pub pitch_at: unsafe extern "C" fn(
        instance: Instance,
        position_mm: f64,
        out_hz: *mut f64,
        found: *mut u32,
        err: StrSink,
    ) -> Status,
    pub timing: unsafe extern "C" fn(instance: Instance, out: *mut TimingC, err: StrSink) -> Status,
    /// `command_json` is a [`crate::InstrumentCommand`] as JSON.
    pub apply_command:
        unsafe extern "C" fn(instance: Instance, command_json: FfiStr, err: StrSink) -> Status,
}

// ---------------------------------------------------------------- controller tuning

/// The controller-tuning kind's functions. Thread rule: `[setup]` (tuning runs offline).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct TunerVTable {
    pub struct_size: u32,
    pub create: CreateFn,
    pub destroy: DestroyFn,
    /// JSON of [`crate::TunerInfo`].
    pub describe: DescribeFn,
    /// `model_json` is a [`crate::IdentifiedModel`]; writes a [`crate::Gains`] as JSON.
    pub compute_gains: unsafe extern "C" fn(
        instance: Instance,
        model_json: FfiStr,
        out: StrSink,
        err: StrSink,
    ) -> Status,
}

// ---------------------------------------------------------------- hardware

/// Goal modes of [`JointGoal::mode`].
pub const GOAL_POSITION: u32 = 0;
/// Effort (current) control, for system identification.
pub const GOAL_EFFORT: u32 = 1;

/// One joint's goal for one control cycle, in SI units (rad, rad/s, N·m).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointGoal {
    pub position: f64,
    pub velocity: f64,
    pub effort: f64,
    /// `GOAL_*`.
    pub mode: u32,
    pub reserved: u32,
}

/// State flags of [`JointState::flags`].
pub const STATE_FAULT: u32 = 1 << 0;
pub const STATE_OVERLOAD: u32 = 1 << 1;
pub const STATE_OVERHEAT: u32 = 1 << 2;
pub const STATE_VOLTAGE: u32 = 1 << 3;
pub const STATE_STALE: u32 = 1 << 4;

/// One joint's measured state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    pub position: f64,
    pub velocity: f64,
    pub effort: f64,
    /// Time of the measurement, ns on the plugin's monotonic clock.
    pub stamp_ns: u64,
    /// `STATE_*` bits.
    pub flags: u32,
    pub reserved: u32,
}

/// The hardware kind's functions. `describe`: `[any]`, cheap. `open`, `close`, `set_gains`:
/// `[setup]`, may block.
/// `write_goals`, `read_states`, `read_audio`: `[control]`, called from the control thread at
/// the control rate; they must not allocate or block for long.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HardwareVTable {
    pub struct_size: u32,
    pub create: CreateFn,
    pub destroy: DestroyFn,
    /// JSON of [`crate::HardwareInfo`].
    pub describe: DescribeFn,
    pub open: unsafe extern "C" fn(instance: Instance, err: StrSink) -> Status,
    pub close: unsafe extern "C" fn(instance: Instance, err: StrSink) -> Status,
    /// `gains_json` is a [`crate::Gains`].
    pub set_gains:
        unsafe extern "C" fn(instance: Instance, gains_json: FfiStr, err: StrSink) -> Status,
    pub write_goals: unsafe extern "C" fn(
        instance: Instance,
        goals: *const JointGoal,
        count: usize,
        err: StrSink,
    ) -> Status,
    /// Fills at most `capacity` states; sets `*count` to the number written.
    pub read_states: unsafe extern "C" fn(
        instance: Instance,
        states: *mut JointState,
        capacity: usize,
        count: *mut usize,
        err: StrSink,
    ) -> Status,
    /// Audio samples captured since the last call (mono, -1..1); `STATUS_UNSUPPORTED` without
    /// an audio input.
    pub read_audio: unsafe extern "C" fn(
        instance: Instance,
        samples: *mut f32,
        capacity: usize,
        count: *mut usize,
        sample_rate_hz: *mut f64,
        err: StrSink,
    ) -> Status,
    /// Appended (a vtable of [`HARDWARE_VTABLE_V1_SIZE`] bytes has none: the host then takes
    /// the goals cycle by cycle). [`crate::Hardware::follow_plan`]: `count` goals, `joints`
    /// per cycle, cycle-major; sets `*accepted` to 1 when the hardware follows the plan itself.
    pub follow_plan: unsafe extern "C" fn(
        instance: Instance,
        goals: *const JointGoal,
        count: usize,
        joints: usize,
        rate_hz: f64,
        accepted: *mut u8,
        err: StrSink,
    ) -> Status,
}

/// The size of the hardware vtable as ABI 1 first froze it (up to `read_audio`): the least a
/// hardware plugin may have; functions after it are called only when its vtable holds them.
pub const HARDWARE_VTABLE_V1_SIZE: usize = 80;

// ---------------------------------------------------------------- layout, frozen

macro_rules! assert_layout {
    ($t:ty, size = $size:expr, $($field:ident @ $offset:expr),* $(,)?) => {
        const _: () = assert!(size_of::<$t>() == $size, concat!("ABI size of ", stringify!($t), " changed"));
        $(const _: () = assert!(offset_of!($t, $field) == $offset, concat!("ABI offset of ", stringify!($t), "::", stringify!($field), " changed"));)*
    };
}

// These hold on the 64-bit targets servoscore supports.
#[cfg(target_pointer_width = "64")]
mod layout {
    use super::*;
    assert_layout!(FfiStr, size = 16, ptr @ 0, len @ 8);
    assert_layout!(StrSink, size = 16, ctx @ 0, write @ 8);
    assert_layout!(HostApi, size = 24, abi_version @ 0, struct_size @ 4, max_log_level @ 8, log @ 16);
    assert_layout!(PluginDescriptor, size = 88,
        abi_version @ 0, struct_size @ 4, kind @ 8, panic_unwind @ 12,
        name @ 16, plugin_version @ 32, sdk_version @ 48, init @ 64, vtable @ 72,
        config_schema @ 80);
    // The base descriptor ends where the first appended field starts.
    const _: () = assert!(offset_of!(PluginDescriptor, config_schema) == DESCRIPTOR_BASE_SIZE);
    // `Option` of a function pointer is one nullable pointer.
    const _: () = assert!(size_of::<Option<ConfigSchemaFn>>() == 8);
    assert_layout!(NoteRequestC, size = 24, hz @ 0, midi @ 8, velocity @ 16, articulation @ 20);
    assert_layout!(PressTargetC, size = 16, position_mm @ 0, depth_mm @ 8);
    assert_layout!(TimingC, size = 24, approach_s @ 0, min_lift_s @ 8, legato_glide_s @ 16);
    assert_layout!(InstrumentVTable, size = 64,
        struct_size @ 0, create @ 8, destroy @ 16, describe @ 24, press_target @ 32,
        pitch_at @ 40, timing @ 48, apply_command @ 56);
    assert_layout!(TunerVTable, size = 40,
        struct_size @ 0, create @ 8, destroy @ 16, describe @ 24, compute_gains @ 32);
    assert_layout!(JointGoal, size = 32, position @ 0, velocity @ 8, effort @ 16, mode @ 24, reserved @ 28);
    assert_layout!(JointState, size = 40,
        position @ 0, velocity @ 8, effort @ 16, stamp_ns @ 24, flags @ 32, reserved @ 36);
    assert_layout!(HardwareVTable, size = 88,
        struct_size @ 0, create @ 8, destroy @ 16, describe @ 24, open @ 32, close @ 40,
        set_gains @ 48, write_goals @ 56, read_states @ 64, read_audio @ 72, follow_plan @ 80);
    const _: () = assert!(HARDWARE_VTABLE_V1_SIZE == offset_of!(HardwareVTable, follow_plan));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ffi_str_round_trip() {
        let s = "C4 → E4";
        let f = FfiStr::new(s);
        // SAFETY: `s` outlives `f`'s use here.
        assert_eq!(unsafe { f.as_str() }.unwrap(), s);
        // SAFETY: the empty string needs no readable bytes.
        assert_eq!(unsafe { FfiStr::EMPTY.as_str() }.unwrap(), "");
    }

    #[test]
    fn abi_version_is_the_first_field() {
        assert_eq!(offset_of!(PluginDescriptor, abi_version), 0);
        assert_eq!(ENTRY_SYMBOL.to_str().unwrap(), "servoscore_plugin_entry");
    }
}
