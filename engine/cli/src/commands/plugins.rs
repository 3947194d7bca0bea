//! `servoscore plugins`: every built-in plugin, the plugin search path, then what the rig uses;
//! `plugins check` (what a plugin is, and its conformance pass) and `plugins install`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use servoscore::plugins::check::CheckReport;
use servoscore::plugins::{self, PluginSource, search};

use crate::args::{PluginCheckArgs, PluginInstallArgs, PluginsAction, PluginsArgs};
use crate::common::{exit_status, rig};

pub fn run(args: PluginsArgs) -> Result<ExitCode> {
    match args.action {
        Some(PluginsAction::Check(check)) => return run_check(check),
        Some(PluginsAction::Install(install)) => return run_install(install),
        None => {}
    }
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
    println!("\nplugin search path (for plugin = \"NAME\" that is not built in):");
    for dir in search::search_path() {
        println!("  {} ({})", dir.path.display(), dir.origin);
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
                    "  {role:<11} {} {} ({} plugin, ABI {}, SDK {}) from {}{}",
                    m.name,
                    m.version,
                    m.kind,
                    m.abi_version,
                    m.sdk_version,
                    m.origin,
                    match plugin.found_in {
                        Some(origin) => format!(", found by name {origin}"),
                        None => ", the rig's path".to_string(),
                    }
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

/// The configuration table of `--config FILE` as TOML text (empty without it).
fn config_text(path: Option<&Path>) -> Result<String> {
    let Some(path) = path else {
        return Ok(String::new());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the configuration file '{}'", path.display()))?;
    // Checked here so that a syntax error names this file, line and column, not the plugin.
    let source = servoscore::SourceFile::new(path.display().to_string(), text);
    let table: toml::Table = toml::from_str(source.text()).map_err(|e| {
        anyhow::anyhow!(
            "invalid configuration file\n{}",
            source.render(&servoscore::files::toml_diagnostic(
                &e,
                "configuration file",
                "write the plugin's configuration table as TOML (what a rig's [….config] holds)",
            ))
        )
    })?;
    Ok(toml::to_string(&table)?)
}

fn check(plugin: &str, config: Option<&Path>) -> Result<(CheckReport, PluginSource)> {
    let config = config_text(config)?;
    let (meta, source) = plugins::locate(plugin)?;
    let report = plugins::check::check(meta, &source, &config)?;
    Ok((report, source))
}

fn print_report(report: &CheckReport) {
    let m = &report.meta;
    if m.origin == "built-in" {
        println!("built-in plugin '{}'", m.name);
    } else {
        println!("{}", m.origin);
    }
    println!("  kind           {}", m.kind);
    println!("  name           {}", m.name);
    println!("  version        {}", m.version);
    println!("  SDK version    {}", m.sdk_version);
    println!(
        "  ABI version    {} (this engine: {})",
        m.abi_version,
        servoscore_plugin_sdk::abi::ABI_VERSION
    );
    // The loader refuses panic = "abort" builds before this point, so a checked plugin unwinds.
    println!("  panic strategy unwind");
    match &report.config_keys {
        None => println!("  config keys    not declared (the plugin has no config_schema)"),
        Some(keys) if keys.is_empty() => println!("  config keys    none"),
        Some(keys) => {
            println!("  config keys");
            for k in keys {
                println!(
                    "    {:<18} {:<18} {:<14} {}",
                    k.name,
                    k.kind,
                    k.default
                        .as_deref()
                        .map_or("no default".to_string(), |d| format!("default {d}")),
                    k.help
                );
            }
        }
    }
    println!("checks");
    for c in &report.checks {
        match &c.failure {
            None => println!("  ok    {}", c.name),
            Some(why) => println!("  FAIL  {}: {why}", c.name),
        }
    }
    let failed = report.failures().count();
    println!(
        "{} checks, {}",
        report.checks.len(),
        if failed == 0 {
            "all passed".to_string()
        } else {
            format!("{failed} failed")
        }
    );
}

fn run_check(args: PluginCheckArgs) -> Result<ExitCode> {
    let (report, _) = check(&args.plugin, args.config.as_deref())?;
    print_report(&report);
    Ok(exit_status(!report.passed()))
}

fn run_install(args: PluginInstallArgs) -> Result<ExitCode> {
    if !args.library.is_file() {
        bail!(
            "'{}' is not a file: give the built library, e.g. target/release/libNAME.so",
            args.library.display()
        );
    }
    let library = args
        .library
        .to_str()
        .with_context(|| format!("'{}' is not a UTF-8 path", args.library.display()))?;
    let (report, _) = check(library, args.config.as_deref())?;
    print_report(&report);
    if !report.passed() {
        bail!(
            "{} failed its checks and was not installed: fix what FAIL says and build it again",
            args.library.display()
        );
    }
    let name = &report.meta.name;
    if !search::is_bare_name(name) || name == "." || name == ".." {
        bail!(
            "{} calls itself {name:?}, which cannot be a file name: give it a plain NAME",
            args.library.display()
        );
    }
    if plugins::builtin_plugins().iter().any(|m| &m.name == name) || name == "ros2" {
        bail!(
            "{} calls itself '{name}', the name of a built-in plugin: a rig's plugin = \"{name}\" always means the built-in, so it would never be found by name; rename it (its NAME), or use it with path = …",
            args.library.display()
        );
    }
    let dir: PathBuf = match args.dir {
        Some(dir) => dir,
        None => search::user_plugin_dir().context(
            "there is no per-user plugin folder (neither XDG_DATA_HOME nor HOME is set): give one with --dir",
        )?,
    };
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the plugin folder '{}'", dir.display()))?;
    let file = search::file_names(name)
        .into_iter()
        .next()
        .expect("at least one file name");
    let target = dir.join(file);
    let bytes = std::fs::read(&args.library)
        .with_context(|| format!("cannot read '{}'", args.library.display()))?;
    // A new file renamed into place: a process that has the old library mapped keeps its copy.
    servoscore::files::write_atomic(&target, &bytes)
        .with_context(|| format!("cannot write '{}'", target.display()))?;
    println!(
        "installed {} as {}: a rig's plugin = \"{name}\" finds it{}",
        args.library.display(),
        target.display(),
        if search::search_path().iter().any(|d| d.path == dir) {
            String::new()
        } else {
            format!(
                " once {} is in SERVOSCORE_PLUGIN_PATH (it is not searched now)",
                dir.display()
            )
        }
    );
    Ok(ExitCode::SUCCESS)
}
