//! The library as servoscore sees it: through its one exported symbol and the C function
//! table, in-process. `servoscore plugins check target/release/{{file}}` then checks the built
//! file through the engine's own loader (README.md).

use std::ffi::c_void;

use servoscore_plugin_sdk::abi::{
    self, ABI_VERSION, FfiStr, Instance, PluginDescriptor, STATUS_OK, Status, StrSink,
};

unsafe extern "C" fn append(ctx: *mut c_void, text: FfiStr) {
    // SAFETY: the tests pass a `String` as the context, the library a valid string.
    unsafe { (*(ctx as *mut String)).push_str(text.as_str().unwrap()) }
}

fn sink(buffer: &mut String) -> StrSink {
    StrSink {
        ctx: buffer as *mut String as *mut c_void,
        write: append,
    }
}

/// The descriptor, checked as the engine checks it.
fn descriptor() -> &'static PluginDescriptor {
    let d = {{crate}}::servoscore_plugin_entry();
    assert!(!d.is_null());
    // SAFETY: the entry point returns a static descriptor built by this SDK.
    let d = unsafe { &*d };
    assert_eq!(d.abi_version, ABI_VERSION);
    assert_eq!(d.panic_unwind, 1, "build with panic = \"unwind\"");
    assert_eq!(d.kind, {{abi_kind}});
    // SAFETY: descriptor strings are 'static.
    assert_eq!(unsafe { d.name.as_str() }.unwrap(), {{crate}}::NAME);
    d
}

/// Creates an instance through `create`; `Err` holds the status and the message.
fn create(create: abi::CreateFn, config: &str) -> Result<Instance, (Status, String)> {
    let (mut err, mut instance) = (String::new(), std::ptr::null_mut());
    // SAFETY: a valid string, out pointer and sink.
    let status = unsafe { create(FfiStr::new(config), &mut instance, sink(&mut err)) };
    if status == STATUS_OK {
        Ok(instance)
    } else {
        Err((status, err))
    }
}

/// The JSON an instance describes itself in.
fn describe(describe: abi::DescribeFn, instance: Instance) -> serde_json::Value {
    let (mut out, mut err) = (String::new(), String::new());
    // SAFETY: a live instance and valid sinks.
    let status = unsafe { describe(instance, sink(&mut out), sink(&mut err)) };
    assert_eq!(status, STATUS_OK, "{err}");
    serde_json::from_str(&out).unwrap()
}

#[test]
fn the_schema_lists_the_keys_and_an_unknown_key_is_refused() {
    let d = descriptor();
    let schema = d.config_schema.expect("the SDK's export_plugin! exports a schema");
    let (mut out, mut err) = (String::new(), String::new());
    // SAFETY: valid sinks.
    assert_eq!(unsafe { schema(sink(&mut out), sink(&mut err)) }, STATUS_OK, "{err}");
    let keys: Vec<servoscore_plugin_sdk::ConfigKey> = serde_json::from_str(&out).unwrap();
    assert!(!keys.is_empty());
    let (_, message) = create(vtable().create, "no_such_key = 1").unwrap_err();
    assert!(message.contains("no_such_key"), "{message}");
}
