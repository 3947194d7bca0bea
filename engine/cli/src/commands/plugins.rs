//! `servoscore plugins`: every built-in plugin, then what the rig uses.

use std::process::ExitCode;

use anyhow::Result;
use servoscore::plugins::{self, PluginSource};

use crate::args::PluginsArgs;
use crate::common::{exit_status, rig};

pub fn run(args: PluginsArgs) -> Result<ExitCode> {
    let rig = rig(args.rig.as_deref())?;
    println!(
        "{:<18} {:<12} {:<9} {:<4} origin",
        "kind", "name", "version", "ABI"
    );
    for m in plugins::builtin_plugins() {
        println!(
            "{:<18} {:<12} {:<9} {:<4} {}",
            m.kind.to_string(),
            m.name,
            m.version,
            m.abi_version,
            m.origin
        );
    }
    println!(
        "\nrig '{}' ({}){}",
        rig.name,
        rig.origin,
        if rig.description.is_empty() {
            String::new()
        } else {
            format!(": {}", rig.description)
        }
    );
    let mut failed = false;
    let uses = [
        ("instrument", Some(&rig.instrument)),
        ("tuning", rig.tuning.as_ref()),
        ("hardware", rig.hardware.as_ref()),
    ];
    for (role, plugin) in uses {
        let Some(plugin) = plugin else {
            println!("  {role:<11} (none)");
            continue;
        };
        match &plugin.source {
            PluginSource::Builtin(name) => {
                let known = plugins::builtin_plugins().iter().any(|m| &m.name == name);
                let note = if known {
                    "built-in"
                } else {
                    "not available in this build"
                };
                println!("  {role:<11} {name} ({note})");
            }
            PluginSource::Path(path) => match plugins::load_library(path) {
                Ok(m) => println!(
                    "  {role:<11} {} {} ({} plugin, ABI {}, SDK {}) from {}",
                    m.name, m.version, m.kind, m.abi_version, m.sdk_version, m.origin
                ),
                Err(e) => {
                    failed = true;
                    println!("  {role:<11} error: {e}");
                }
            },
        }
    }
    Ok(exit_status(failed))
}
