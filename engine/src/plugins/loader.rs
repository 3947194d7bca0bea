//! Loading plugin libraries: open, check the descriptor, `init`, and never unload.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use servoscore_plugin_sdk::abi::{self, FfiStr, HostApi, PluginDescriptor, Status};

use super::{PluginError, PluginKind, PluginMeta};

/// A loaded library: checked, initialised, and leaked (a library is never unloaded: its thread
/// locals and statics may still be in use, and unloading Rust libraries crashes at thread exit).
pub(crate) struct Library {
    pub path: PathBuf,
    pub meta: PluginMeta,
    /// The kind's function table (checked to be long enough for this ABI).
    vtable: *const std::ffi::c_void,
    /// The descriptor's `config_schema`, when the library's descriptor is long enough to have
    /// one (libraries built before it was appended are not).
    pub config_schema: Option<abi::ConfigSchemaFn>,
}

// SAFETY: the descriptor is immutable 'static data of a library that is never unloaded.
unsafe impl Send for Library {}
// SAFETY: as above.
unsafe impl Sync for Library {}

impl Library {
    /// The kind's vtable.
    ///
    /// # Safety
    /// `T` must be the vtable type of `self.meta.kind`.
    pub unsafe fn vtable<T>(&self) -> &'static T {
        // SAFETY: the loader checked the kind; the vtable is 'static data of the library.
        unsafe { &*(self.vtable as *const T) }
    }
}

/// Libraries already loaded, by canonical path.
fn loaded() -> &'static Mutex<HashMap<PathBuf, &'static Library>> {
    static LOADED: OnceLock<Mutex<HashMap<PathBuf, &'static Library>>> = OnceLock::new();
    LOADED.get_or_init(Default::default)
}

/// The host side of logging: a plugin's log line goes to the engine's log under
/// `plugin::<target>`. Catches its own panics: a panic must not unwind into the plugin.
unsafe extern "C" fn host_log(level: u32, target: FfiStr, message: FfiStr) {
    let _ = std::panic::catch_unwind(|| {
        // SAFETY: the plugin passes valid strings for the call.
        let (target, message) = unsafe { (target.as_str(), message.as_str()) };
        let level = match level {
            abi::LOG_ERROR => log::Level::Error,
            abi::LOG_WARN => log::Level::Warn,
            abi::LOG_INFO => log::Level::Info,
            abi::LOG_DEBUG => log::Level::Debug,
            _ => log::Level::Trace,
        };
        log::log!(target: "plugin", level, "{}: {}", target.unwrap_or("?"), message.unwrap_or("(not UTF-8)"));
    });
}

fn host_api() -> &'static HostApi {
    static API: OnceLock<HostApi> = OnceLock::new();
    API.get_or_init(|| HostApi {
        abi_version: abi::ABI_VERSION,
        struct_size: size_of::<HostApi>() as u32,
        max_log_level: match log::max_level() {
            log::LevelFilter::Off => 0,
            log::LevelFilter::Error => abi::LOG_ERROR,
            log::LevelFilter::Warn => abi::LOG_WARN,
            log::LevelFilter::Info => abi::LOG_INFO,
            log::LevelFilter::Debug => abi::LOG_DEBUG,
            log::LevelFilter::Trace => abi::LOG_TRACE,
        },
        log: host_log,
    })
}

/// The whole `source()` chain of an error: libloading 0.9 keeps dlopen's reason there.
fn reason(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// Loads (or finds already loaded) the plugin library at `path`.
pub(crate) fn load(path: &Path) -> Result<&'static Library, PluginError> {
    let canonical = std::fs::canonicalize(path).map_err(|e| PluginError::Open {
        path: path.to_path_buf(),
        reason: format!("{e} (a rig file's `path` is relative to the rig file)"),
    })?;
    let mut loaded = loaded().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(library) = loaded.get(&canonical) {
        return Ok(library);
    }
    let library = open(&canonical)?;
    let library: &'static Library = Box::leak(Box::new(library));
    loaded.insert(canonical, library);
    Ok(library)
}

fn open(path: &Path) -> Result<Library, PluginError> {
    let err =
        |kind: fn(PathBuf, String) -> PluginError, reason: String| kind(path.to_path_buf(), reason);
    // RTLD_NOW: an unresolved symbol fails here, not at the first call in the middle of a
    // performance.
    // SAFETY: loading runs the library's initialisers; plugins are trusted code (docs/plugins.md).
    let handle = unsafe {
        libloading::os::unix::Library::open(
            Some(path),
            libloading::os::unix::RTLD_NOW | libloading::os::unix::RTLD_LOCAL,
        )
    }
    .map_err(|e| {
        err(
            |path, reason| PluginError::Open { path, reason },
            reason(&e),
        )
    })?;
    let handle: &'static libloading::os::unix::Library = Box::leak(Box::new(handle));
    // SAFETY: the symbol, if present, has the SDK's entry signature.
    let entry: abi::EntryFn =
        unsafe { handle.get::<abi::EntryFn>(abi::ENTRY_SYMBOL.to_bytes_with_nul()) }
            .map(|symbol| *symbol)
            .map_err(|e| {
                err(
                    |path, reason| PluginError::NoEntry { path, reason },
                    reason(&e),
                )
            })?;
    let descriptor = std::panic::catch_unwind(|| {
        // SAFETY: calling the entry point is the ABI contract.
        unsafe { entry() }
    })
    .map_err(|_| PluginError::Descriptor {
        path: path.to_path_buf(),
        problem: "its entry point panicked".into(),
    })?;
    from_descriptor(path, descriptor)
}

/// Checks the descriptor a library's entry point returned and initialises the library.
fn from_descriptor(
    path: &Path,
    descriptor: *const PluginDescriptor,
) -> Result<Library, PluginError> {
    if descriptor.is_null() {
        return Err(PluginError::Descriptor {
            path: path.to_path_buf(),
            problem: "its entry point returned no descriptor".into(),
        });
    }
    // Read the version alone before trusting anything else about the descriptor.
    // SAFETY: the descriptor starts with a u32 in every ABI version.
    let abi_version = unsafe { std::ptr::addr_of!((*descriptor).abi_version).read() };
    if abi_version != abi::ABI_VERSION {
        return Err(PluginError::Abi {
            path: path.to_path_buf(),
            found: abi_version,
        });
    }
    // SAFETY: the version matches, so the descriptor starts with ABI 1's fields; only its first
    // DESCRIPTOR_BASE_SIZE bytes are known to exist until `struct_size` says more, so fields
    // are read one at a time through the raw pointer, never through a `&PluginDescriptor`.
    let struct_size = unsafe { std::ptr::addr_of!((*descriptor).struct_size).read() };
    if (struct_size as usize) < abi::DESCRIPTOR_BASE_SIZE {
        return Err(PluginError::Descriptor {
            path: path.to_path_buf(),
            problem: format!(
                "its descriptor is {} bytes, shorter than ABI {} requires",
                struct_size,
                abi::ABI_VERSION
            ),
        });
    }
    // SAFETY: within the base size checked above.
    let d = unsafe { BaseDescriptor::read(descriptor) };
    // Appended fields: present only when the plugin's descriptor is long enough (docs/plugins.md
    // §7, "growth is append-only").
    let schema_end = std::mem::offset_of!(PluginDescriptor, config_schema)
        + size_of::<Option<abi::ConfigSchemaFn>>();
    let config_schema = if struct_size as usize >= schema_end {
        // SAFETY: `struct_size` says the field is there.
        unsafe { std::ptr::addr_of!((*descriptor).config_schema).read() }
    } else {
        None
    };
    let kind = PluginKind::from_abi(d.kind).ok_or_else(|| PluginError::Descriptor {
        path: path.to_path_buf(),
        problem: format!("it declares an unknown plugin kind {}", d.kind),
    })?;
    if d.panic_unwind != 1 {
        return Err(PluginError::PanicAbort {
            path: path.to_path_buf(),
        });
    }
    // SAFETY: descriptor strings are 'static in the library.
    let text = |s: FfiStr, what: &str| {
        unsafe { s.as_str() }
            .map(str::to_string)
            .map_err(|_| PluginError::Descriptor {
                path: path.to_path_buf(),
                problem: format!("its {what} is not UTF-8"),
            })
    };
    let meta = PluginMeta {
        kind,
        name: text(d.name, "name")?,
        version: text(d.plugin_version, "version")?,
        sdk_version: text(d.sdk_version, "SDK version")?,
        abi_version,
        origin: path.display().to_string(),
    };
    if d.vtable.is_null() {
        return Err(PluginError::Descriptor {
            path: path.to_path_buf(),
            problem: "it has no function table".into(),
        });
    }
    // SAFETY: the vtable of every kind starts with its u32 size.
    let vtable_size = unsafe { (d.vtable as *const u32).read() } as usize;
    let needed = match kind {
        PluginKind::Instrument => size_of::<abi::InstrumentVTable>(),
        PluginKind::Tuner => size_of::<abi::TunerVTable>(),
        // Functions appended later are optional: the adapter checks for each.
        PluginKind::Hardware => abi::HARDWARE_VTABLE_V1_SIZE,
    };
    if vtable_size < needed {
        return Err(PluginError::Descriptor {
            path: path.to_path_buf(),
            problem: format!(
                "its {kind} function table is {vtable_size} bytes, ABI {} needs {needed}",
                abi::ABI_VERSION
            ),
        });
    }
    let init = d.init;
    let status = std::panic::catch_unwind(|| {
        // SAFETY: the host API is 'static.
        unsafe { init(host_api() as *const HostApi) }
    })
    .unwrap_or(abi::STATUS_PANICKED);
    if status != abi::STATUS_OK {
        return Err(PluginError::Descriptor {
            path: path.to_path_buf(),
            problem: format!("its init failed (status {status})"),
        });
    }
    Ok(Library {
        path: path.to_path_buf(),
        meta,
        vtable: d.vtable,
        config_schema,
    })
}

/// The fields of ABI 1's first descriptor, copied out of a plugin's descriptor.
struct BaseDescriptor {
    kind: u32,
    panic_unwind: u32,
    name: FfiStr,
    plugin_version: FfiStr,
    sdk_version: FfiStr,
    init: unsafe extern "C" fn(host: *const HostApi) -> Status,
    vtable: *const std::ffi::c_void,
}

impl BaseDescriptor {
    /// # Safety
    /// `d` must point to at least [`abi::DESCRIPTOR_BASE_SIZE`] bytes of an ABI 1 descriptor.
    unsafe fn read(d: *const PluginDescriptor) -> BaseDescriptor {
        use std::ptr::addr_of;
        // SAFETY: every field read lies within the base size (asserted in the SDK's layout).
        unsafe {
            BaseDescriptor {
                kind: addr_of!((*d).kind).read(),
                panic_unwind: addr_of!((*d).panic_unwind).read(),
                name: addr_of!((*d).name).read(),
                plugin_version: addr_of!((*d).plugin_version).read(),
                sdk_version: addr_of!((*d).sdk_version).read(),
                init: addr_of!((*d).init).read(),
                vtable: addr_of!((*d).vtable).read(),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_otamatone::Otamatone;
    use servoscore_plugin_sdk::guest;

    static VTABLE: abi::InstrumentVTable = guest::instrument_vtable::<Otamatone>();

    unsafe extern "C" fn init_ok(_host: *const HostApi) -> Status {
        abi::STATUS_OK
    }

    /// Must never be called: it stands where an older descriptor ends.
    unsafe extern "C" fn schema_past_the_end(_out: abi::StrSink, _err: abi::StrSink) -> Status {
        std::process::abort()
    }

    const fn descriptor(struct_size: u32) -> PluginDescriptor {
        PluginDescriptor {
            struct_size,
            // In-process the SDK's own `init` would install its logger and panic hook in the
            // test binary; the loader only needs a successful one.
            init: init_ok,
            config_schema: Some(schema_past_the_end),
            ..guest::descriptor(
                abi::KIND_INSTRUMENT,
                "old",
                "0.0.1",
                true,
                &VTABLE as *const abi::InstrumentVTable as *const std::ffi::c_void,
            )
        }
    }

    /// A library built before `config_schema` was appended has an 80-byte descriptor: it
    /// loads, and the bytes past its end are never read as the field.
    #[test]
    fn a_descriptor_from_before_config_schema_loads_without_it() {
        static OLD: PluginDescriptor = descriptor(abi::DESCRIPTOR_BASE_SIZE as u32);
        let library = from_descriptor(Path::new("old.so"), &OLD).unwrap();
        assert_eq!(library.meta.name, "old");
        assert!(library.config_schema.is_none());

        static NEW: PluginDescriptor = descriptor(size_of::<PluginDescriptor>() as u32);
        let library = from_descriptor(Path::new("new.so"), &NEW).unwrap();
        assert!(library.config_schema.is_some());

        static SHORT: PluginDescriptor = descriptor(abi::DESCRIPTOR_BASE_SIZE as u32 - 8);
        let Err(err) = from_descriptor(Path::new("short.so"), &SHORT) else {
            panic!("a descriptor shorter than ABI 1's is refused")
        };
        assert!(
            err.to_string().contains("shorter than ABI 1 requires"),
            "{err}"
        );
    }
}
