//! Plugins at run time: the built-in ones, and dynamic libraries named in a rig file.
//!
//! Every plugin, built in or loaded, is used through the SDK's traits (`Instrument`, `Tuner`,
//! `Hardware`); a loaded one sits behind an adapter ([`adapters`]) that calls its C function
//! table, catches what can go wrong at the boundary, and poisons the instance after a panic.
//! Libraries are loaded with `RTLD_NOW`, checked before use ([`loader`]), and never unloaded.

mod adapters;
mod builtin;
pub mod check;
mod loader;
pub mod search;

use std::fmt;
use std::path::{Path, PathBuf};

use servoscore_plugin_sdk::abi;
use servoscore_plugin_sdk::{Hardware, Instrument, Tuner};

pub use builtin::builtin_plugins;

/// Where a plugin comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PluginSource {
    /// Linked into the engine, by name (`otamatone`, `default`).
    Builtin(String),
    /// A dynamic library.
    Path(PathBuf),
}

impl fmt::Display for PluginSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PluginSource::Builtin(name) => write!(f, "built-in plugin '{name}'"),
            PluginSource::Path(path) => write!(f, "plugin library {}", path.display()),
        }
    }
}

/// The three kinds of plugin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PluginKind {
    Instrument,
    Tuner,
    Hardware,
}

impl PluginKind {
    fn from_abi(kind: u32) -> Option<PluginKind> {
        match kind {
            abi::KIND_INSTRUMENT => Some(PluginKind::Instrument),
            abi::KIND_TUNER => Some(PluginKind::Tuner),
            abi::KIND_HARDWARE => Some(PluginKind::Hardware),
            _ => None,
        }
    }
}

impl fmt::Display for PluginKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PluginKind::Instrument => "instrument",
            PluginKind::Tuner => "controller-tuning",
            PluginKind::Hardware => "hardware",
        })
    }
}

/// What a plugin says about itself, and where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PluginMeta {
    pub kind: PluginKind,
    pub name: String,
    pub version: String,
    pub sdk_version: String,
    pub abi_version: u32,
    /// `built-in` or the library's path.
    pub origin: String,
}

/// Why a plugin could not be loaded or created. Every message names the library (or built-in)
/// and says what to do.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PluginError {
    #[error("cannot load plugin library {path}: {reason}")]
    Open { path: PathBuf, reason: String },
    #[error(
        "{path} is not a servoscore plugin: it does not export `servoscore_plugin_entry` ({reason}); export one with servoscore_plugin_sdk::export_plugin!"
    )]
    NoEntry { path: PathBuf, reason: String },
    #[error(
        "plugin library {path} speaks plugin ABI {found}, this engine speaks ABI {expected}: rebuild the plugin against this servoscore-plugin-sdk",
        expected = abi::ABI_VERSION
    )]
    Abi { path: PathBuf, found: u32 },
    #[error(
        "plugin library {path} was built with panic = \"abort\": one panic in it would kill the engine; build it with panic = \"unwind\" (the default)"
    )]
    PanicAbort { path: PathBuf },
    #[error("plugin library {path} is unusable: {problem}")]
    Descriptor { path: PathBuf, problem: String },
    #[error("{plugin} is a {found} plugin, not the {wanted} plugin it is asked to be")]
    WrongKind {
        plugin: PluginSource,
        found: PluginKind,
        wanted: PluginKind,
    },
    #[error("there is no built-in {kind} plugin '{name}' (built in: {available})")]
    UnknownBuiltin {
        kind: PluginKind,
        name: String,
        available: String,
    },
    #[error("{plugin} could not start: {message}")]
    Create {
        plugin: PluginSource,
        message: String,
    },
    #[error("{message}")]
    NotFound { name: String, message: String },
}

/// What a rig's `plugin = "<name>"` in a table of `kind` means: the built-in plugin of that
/// kind and name, else the library of that name in the search path ([`search`]), else — when a
/// built-in of another kind has the name — that built-in, so that the error is the kind's.
/// `Err` says where it looked and what to do.
pub fn resolve_name(
    kind: PluginKind,
    name: &str,
) -> Result<(PluginSource, Option<search::SearchOrigin>), String> {
    if builtin::is_builtin(kind, name) {
        return Ok((PluginSource::Builtin(name.to_string()), None));
    }
    if !search::is_bare_name(name) {
        return Err(format!(
            "plugin = {name:?} is a path: `plugin` takes a plugin's name; write path = {name:?} for a library file"
        ));
    }
    let dirs = search::search_path();
    if let Some(found) = search::find_in(name, &dirs) {
        return Ok((PluginSource::Path(found.path), Some(found.origin)));
    }
    let other_kind = [
        PluginKind::Instrument,
        PluginKind::Tuner,
        PluginKind::Hardware,
    ]
    .into_iter()
    .any(|k| builtin::is_builtin(k, name));
    if other_kind {
        return Ok((PluginSource::Builtin(name.to_string()), None));
    }
    Err(format!(
        "there is no built-in {kind} plugin '{name}' (built in: {}), and {}",
        builtin::available(kind),
        search::not_found_message(name, &dirs)
    ))
}

/// What `servoscore plugins check ARG` checks: the library file `arg` when there is one, else
/// the built-in plugin of that name, else the library of that name in the search path.
pub fn locate(arg: &str) -> Result<(PluginMeta, PluginSource), PluginError> {
    let path = Path::new(arg);
    if path.is_file() || !search::is_bare_name(arg) {
        let meta = load_library(path)?;
        return Ok((meta, PluginSource::Path(path.to_path_buf())));
    }
    if let Some(meta) = builtin_plugins().into_iter().find(|m| m.name == arg) {
        return Ok((meta, PluginSource::Builtin(arg.to_string())));
    }
    let dirs = search::search_path();
    match search::find_in(arg, &dirs) {
        Some(found) => {
            let mut meta = load_library(&found.path)?;
            meta.origin = format!("{} ({})", found.path.display(), found.origin);
            Ok((meta, PluginSource::Path(found.path)))
        }
        None => Err(PluginError::NotFound {
            name: arg.to_string(),
            message: format!(
                "'{arg}' is no library file and no built-in plugin, and {}\ngive the library's file (e.g. target/release/{}), or put it in one of these folders (`servoscore plugins install <library>`)",
                search::not_found_message(arg, &dirs),
                search::file_names(arg)[0]
            ),
        }),
    }
}

/// Loads the library at `path` (once per path) and returns what it is.
pub fn load_library(path: &Path) -> Result<PluginMeta, PluginError> {
    loader::load(path).map(|library| library.meta.clone())
}

/// The configuration keys a plugin declares (`None`: it declares none). For a library, this
/// loads it.
pub fn config_schema(
    kind: PluginKind,
    source: &PluginSource,
) -> Result<Option<Vec<servoscore_plugin_sdk::ConfigKey>>, PluginError> {
    match source {
        PluginSource::Builtin(name) => Ok(builtin::config_schema(kind, name)),
        PluginSource::Path(path) => adapters::config_schema(dynamic(path, kind)?),
    }
}

fn dynamic(path: &Path, wanted: PluginKind) -> Result<&'static loader::Library, PluginError> {
    let library = loader::load(path)?;
    if library.meta.kind != wanted {
        return Err(PluginError::WrongKind {
            plugin: PluginSource::Path(path.to_path_buf()),
            found: library.meta.kind,
            wanted,
        });
    }
    Ok(library)
}

/// Creates an instrument from `source` with its configuration (TOML text).
pub fn instrument(
    source: &PluginSource,
    config_toml: &str,
) -> Result<Box<dyn Instrument>, PluginError> {
    match source {
        PluginSource::Builtin(name) => builtin::instrument(name, config_toml),
        PluginSource::Path(path) => {
            let library = dynamic(path, PluginKind::Instrument)?;
            Ok(Box::new(adapters::DynInstrument::create(
                library,
                config_toml,
            )?))
        }
    }
}

/// Creates a controller tuner from `source` with its configuration (TOML text).
pub fn tuner(source: &PluginSource, config_toml: &str) -> Result<Box<dyn Tuner>, PluginError> {
    match source {
        PluginSource::Builtin(name) => builtin::tuner(name, config_toml),
        PluginSource::Path(path) => {
            let library = dynamic(path, PluginKind::Tuner)?;
            Ok(Box::new(adapters::DynTuner::create(library, config_toml)?))
        }
    }
}

/// Creates a hardware driver from `source` with its configuration (TOML text).
pub fn hardware(
    source: &PluginSource,
    config_toml: &str,
) -> Result<Box<dyn Hardware>, PluginError> {
    match source {
        PluginSource::Builtin(name) => builtin::hardware(name, config_toml),
        PluginSource::Path(path) => {
            let library = dynamic(path, PluginKind::Hardware)?;
            Ok(Box::new(adapters::DynHardware::create(
                library,
                config_toml,
            )?))
        }
    }
}
