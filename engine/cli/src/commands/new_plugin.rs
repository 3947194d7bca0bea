//! `servoscore new-plugin NAME --kind …`: a plugin crate that builds outside this repository,
//! from the templates in `new_plugin/` (docs/plugins.md, "From zero to a played note").

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use servoscore::plugins::{self, search};

use crate::args::{NewPluginArgs, NewPluginKind};

/// The repository this servoscore was built from (engine/cli/../..): its SDK, docs and scores,
/// when it is still there.
const REPOSITORY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

const CARGO_TOML: &str = include_str!("new_plugin/Cargo.toml.in");
const README: &str = include_str!("new_plugin/README.md.in");
const RIG_HEADER: &str = include_str!("new_plugin/rig.toml.in");
const TEST_COMMON: &str = include_str!("new_plugin/test_common.rs");

/// What differs between the kinds.
struct Kind {
    word: &'static str,
    abi_kind: &'static str,
    trait_name: &'static str,
    plugin_trait: &'static str,
    source: &'static str,
    test: &'static str,
}

fn kind(kind: NewPluginKind) -> Kind {
    match kind {
        NewPluginKind::Instrument => Kind {
            word: "instrument",
            abi_kind: "abi::KIND_INSTRUMENT",
            trait_name: "Instrument",
            plugin_trait: "InstrumentPlugin",
            source: include_str!("new_plugin/instrument.rs"),
            test: include_str!("new_plugin/test_instrument.rs"),
        },
        NewPluginKind::Tuner => Kind {
            word: "tuner",
            abi_kind: "abi::KIND_TUNER",
            trait_name: "Tuner",
            plugin_trait: "TunerPlugin",
            source: include_str!("new_plugin/tuner.rs"),
            test: include_str!("new_plugin/test_tuner.rs"),
        },
        NewPluginKind::Hardware => Kind {
            word: "hardware",
            abi_kind: "abi::KIND_HARDWARE",
            trait_name: "Hardware",
            plugin_trait: "HardwarePlugin",
            source: include_str!("new_plugin/hardware.rs"),
            test: include_str!("new_plugin/test_hardware.rs"),
        },
    }
}

/// A plugin name that is also a crate name and a file name: a letter, then letters, digits,
/// `-` and `_`.
fn check_name(name: &str) -> Result<()> {
    let mut chars = name.chars();
    let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !ok {
        bail!(
            "'{name}' cannot be a plugin name: start with a letter and use letters, digits, - and _ (it names the crate and the library file)"
        );
    }
    let builtin = plugins::builtin_plugins().iter().any(|m| m.name == name) || name == "ros2";
    if builtin {
        bail!(
            "'{name}' is the name of a built-in plugin: a rig's plugin = \"{name}\" would always mean the built-in; choose another name"
        );
    }
    Ok(())
}

/// `my-marimba` → `MyMarimba`.
fn type_name(name: &str) -> String {
    name.split(['-', '_'])
        .filter(|part| !part.is_empty())
        .map(|part| {
            let mut chars = part.chars();
            chars
                .next()
                .map(|c| c.to_ascii_uppercase().to_string() + chars.as_str())
                .unwrap_or_default()
        })
        .collect()
}

/// The SDK folder: `--sdk`, else this repository's `plugins/sdk`, made absolute so that the
/// crate builds from wherever it is.
fn sdk_dir(given: Option<&Path>) -> Result<PathBuf> {
    let (dir, what) = match given {
        Some(dir) => (dir.to_path_buf(), "--sdk"),
        None => (
            Path::new(REPOSITORY).join("plugins").join("sdk"),
            "the SDK this servoscore was built from",
        ),
    };
    let dir = std::fs::canonicalize(&dir).with_context(|| {
        format!(
            "{what} is not at {}: give the folder of servoscore's plugins/sdk with --sdk PATH",
            dir.display()
        )
    })?;
    if !dir.join("Cargo.toml").is_file() {
        bail!(
            "{} has no Cargo.toml: --sdk takes the folder of servoscore's plugins/sdk",
            dir.display()
        );
    }
    Ok(dir)
}

/// A string as a TOML basic string's contents (the path goes into Cargo.toml).
fn toml_escaped(text: &str) -> String {
    let quoted = toml::Value::String(text.to_string()).to_string();
    quoted[1..quoted.len() - 1].to_string()
}

/// The rig's tables for `kind`: the plugin by name, with what it needs around it.
fn rig_tables(kind: NewPluginKind, name: &str) -> Result<toml::Table> {
    let table = |text: &str| -> toml::Table { toml::from_str(text).expect("valid template TOML") };
    Ok(match kind {
        NewPluginKind::Instrument => {
            let mut rig = table(
                "[instrument.config]\nlowest = 60\nkeys = 25\nspacing_mm = 20.0\ndepth_mm = 3.0\n",
            );
            rig["instrument"]
                .as_table_mut()
                .expect("a table")
                .insert("plugin".into(), name.into());
            rig
        }
        NewPluginKind::Tuner => {
            // The built-in simulated rig, tuned by this plugin: `play` works as it is.
            let mut rig = table(servoscore::rig::BUILTIN_RIG_TOML);
            rig.remove("name");
            rig.remove("description");
            rig.insert(
                "tuning".into(),
                table(&format!("plugin = {:?}", name)).into(),
            );
            rig
        }
        NewPluginKind::Hardware => {
            // The otamatone compiles and checks on it; `play` needs [instrument.placement]
            // (rigs/sim.toml shows one) and joints that are the robot's.
            let joints: Vec<toml::Value> = servoscore::rig::Rig::builtin()
                .arm
                .model
                .joints
                .iter()
                .map(|j| toml::Value::String(j.name.clone()))
                .collect();
            let mut rig = table(
                "[instrument]\nplugin = \"otamatone\"\n[robot]\nmodel = \"sciurus17_left_arm\"\n",
            );
            let mut hardware = toml::Table::new();
            hardware.insert("plugin".into(), name.into());
            let mut config = toml::Table::new();
            config.insert("joints".into(), toml::Value::Array(joints));
            hardware.insert("config".into(), config.into());
            rig.insert("hardware".into(), hardware.into());
            rig
        }
    })
}

/// Writes `files` (relative path, contents) under `dir`, which must not exist yet; built in a
/// temporary folder beside it and renamed into place, so an interrupted run leaves nothing
/// half-written.
fn write_crate(dir: &Path, files: &[(&str, String)]) -> Result<()> {
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create '{}'", parent.display()))?;
    let staging = tempfile::Builder::new()
        .prefix(".new-plugin-")
        .tempdir_in(parent)
        .with_context(|| format!("cannot write in '{}'", parent.display()))?;
    for (path, contents) in files {
        let path = staging.path().join(path);
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder)?;
        }
        std::fs::write(&path, contents)
            .with_context(|| format!("cannot write '{}'", path.display()))?;
    }
    let staged = staging.keep();
    // rename refuses to replace a non-empty folder; the check before is for a clear message.
    std::fs::rename(&staged, dir).map_err(|e| {
        let _ = std::fs::remove_dir_all(&staged);
        anyhow::anyhow!("cannot create '{}': {e}", dir.display())
    })
}

pub fn run(args: NewPluginArgs) -> Result<ExitCode> {
    check_name(&args.name)?;
    let k = kind(args.kind);
    let sdk = sdk_dir(args.sdk.as_deref())?;
    let parent = args.dir.unwrap_or_else(|| PathBuf::from("."));
    let dir = parent.join(&args.name);
    if dir.exists() {
        bail!(
            "'{}' already exists: new-plugin writes a new folder and never changes one; choose another --dir or NAME",
            dir.display()
        );
    }
    let crate_name = args.name.replace('-', "_");
    let file = format!(
        "{}{crate_name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let rig_file = format!("{}-rig.toml", args.name);
    let repository = std::fs::canonicalize(REPOSITORY).ok();
    let mary = repository
        .as_ref()
        .map(|r| r.join("scores").join("mary.score"))
        .filter(|p| p.is_file())
        .map_or("scores/mary.score".to_string(), |p| p.display().to_string());
    let docs = repository
        .as_ref()
        .map(|r| r.join("docs").join("plugins.md"))
        .filter(|p| p.is_file())
        .map_or("docs/plugins.md".to_string(), |p| p.display().to_string());
    let try_line = match args.kind {
        NewPluginKind::Instrument => format!("servoscore compile {mary} --rig {rig_file}"),
        NewPluginKind::Tuner => format!("servoscore play {mary} --rig {rig_file}"),
        NewPluginKind::Hardware => format!("servoscore check {mary} --rig {rig_file}"),
    };
    let type_name = type_name(&args.name);
    let fill = |template: &str| {
        template
            .replace("{{name}}", &args.name)
            .replace("{{crate}}", &crate_name)
            .replace("{{type}}", &type_name)
            .replace("{{kind}}", k.word)
            .replace("{{file}}", &file)
            .replace("{{trait}}", k.trait_name)
            .replace("{{plugin_trait}}", k.plugin_trait)
            .replace("{{abi_kind}}", k.abi_kind)
            .replace("{{rig}}", &rig_file)
            .replace("{{docs}}", &docs)
            .replace("{{try}}", &try_line)
    };
    let cargo_toml = fill(CARGO_TOML).replace("{{sdk}}", &toml_escaped(&sdk.display().to_string()));
    let readme = fill(README).replace("{{sdk}}", &sdk.display().to_string());
    let rig = fill(RIG_HEADER).replace(
        "{{tables}}",
        &toml::to_string(&rig_tables(args.kind, &args.name)?)?,
    );
    let files = [
        ("Cargo.toml", cargo_toml),
        ("README.md", readme),
        ("src/lib.rs", fill(k.source)),
        ("tests/abi.rs", fill(TEST_COMMON) + &fill(k.test)),
        (rig_file.as_str(), rig),
        (".gitignore", "/target\n".to_string()),
    ];
    write_crate(&dir, &files)?;
    // The name a rig uses must find the built file once installed: say so if it cannot.
    let installed = search::file_names(&args.name)[0].clone();
    println!(
        "wrote the {} plugin '{}' in {}:\n  cd {}\n  cargo build --release\n  servoscore plugins check target/release/{file}\n  servoscore plugins install target/release/{file}   # as {installed}\n  {try_line}",
        k.word,
        args.name,
        dir.display(),
        dir.display(),
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_become_types_and_bad_names_are_refused() {
        assert_eq!(type_name("my-marimba"), "MyMarimba");
        assert_eq!(type_name("marimba"), "Marimba");
        assert_eq!(type_name("two_words-3"), "TwoWords3");
        assert!(check_name("marimba").is_ok());
        for bad in ["", "3d", "a/b", "a b", "sim", "otamatone"] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
    }
}
