//! A test library that is a perfectly good cdylib but not a servoscore plugin: it exports a C
//! function, just not `servoscore_plugin_entry`, so the engine must say the entry symbol is
//! missing.

/// Some other exported function (the ABI version it was built against, to use the SDK).
#[unsafe(no_mangle)]
pub extern "C" fn servoscore_test_plugin_not_the_entry() -> u32 {
    servoscore_plugin_sdk::abi::ABI_VERSION
}
