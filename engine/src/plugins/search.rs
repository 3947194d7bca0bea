//! Plugin libraries found by name: a rig's `plugin = "marimba"` that names no built-in plugin
//! is looked for as a library file in the plugin search path (docs/plugins.md §6):
//!
//! 1. each folder of `SERVOSCORE_PLUGIN_PATH` (separated like `PATH`: `:` on Unix), in order;
//! 2. the per-user folder, `$XDG_DATA_HOME/servoscore/plugins` (default
//!    `~/.local/share/servoscore/plugins`), where `servoscore plugins install` puts libraries;
//! 3. the folder of the running `servoscore` binary (in this workspace `target/debug/` or
//!    `target/release/`, where cargo also writes the example plugins of the same profile).
//!
//! In each folder the file is `lib<name>.so`, then `<name>.so` (the platform's names:
//! `lib<name>.dylib` on macOS, `<name>.dll` on Windows), then the same with `-` as `_` (cargo's
//! file name for a package `my-instrument`). The first match wins. Built-in names come first and
//! are never looked up: a library called `libsim.so` cannot replace the built-in `sim` (name it
//! with `path = …` instead), so a rig that works means the same on every machine.

use std::fmt;
use std::path::{Path, PathBuf};

/// The environment variable of folders searched first.
pub const PLUGIN_PATH_VAR: &str = "SERVOSCORE_PLUGIN_PATH";

/// Why a folder is in the search path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchOrigin {
    /// A folder of `SERVOSCORE_PLUGIN_PATH`.
    EnvPath,
    /// The per-user folder.
    User,
    /// The folder of the running binary.
    BesideBinary,
}

impl fmt::Display for SearchOrigin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SearchOrigin::EnvPath => PLUGIN_PATH_VAR,
            SearchOrigin::User => "the per-user plugin folder",
            SearchOrigin::BesideBinary => "beside the servoscore binary",
        })
    }
}

/// One folder of the search path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SearchDir {
    pub path: PathBuf,
    pub origin: SearchOrigin,
}

/// The per-user plugin folder: `$XDG_DATA_HOME/servoscore/plugins`, or
/// `$HOME/.local/share/servoscore/plugins` when `XDG_DATA_HOME` is unset, empty or relative (the
/// XDG base directory rules). `None` without a home folder either.
pub fn user_plugin_dir() -> Option<PathBuf> {
    let data = std::env::var_os("XDG_DATA_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| {
            std::env::var_os("HOME")
                .map(PathBuf::from)
                .filter(|p| p.is_absolute())
                .map(|home| home.join(".local").join("share"))
        })?;
    Some(data.join("servoscore").join("plugins"))
}

/// The folders searched, in order (a folder listed twice is searched once).
pub fn search_path() -> Vec<SearchDir> {
    let mut dirs: Vec<SearchDir> = Vec::new();
    let mut push = |path: PathBuf, origin| {
        if !path.as_os_str().is_empty() && !dirs.iter().any(|d| d.path == path) {
            dirs.push(SearchDir { path, origin });
        }
    };
    if let Some(value) = std::env::var_os(PLUGIN_PATH_VAR) {
        for path in std::env::split_paths(&value) {
            push(path, SearchOrigin::EnvPath);
        }
    }
    if let Some(user) = user_plugin_dir() {
        push(user, SearchOrigin::User);
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
    {
        push(dir, SearchOrigin::BesideBinary);
    }
    dirs
}

/// The file names plugin `name` may have, in the order they are tried.
pub fn file_names(name: &str) -> Vec<String> {
    use std::env::consts::{DLL_PREFIX, DLL_SUFFIX};
    let underscored = name.replace('-', "_");
    let mut names = vec![
        format!("{DLL_PREFIX}{name}{DLL_SUFFIX}"),
        format!("{name}{DLL_SUFFIX}"),
        format!("{DLL_PREFIX}{underscored}{DLL_SUFFIX}"),
    ];
    let mut seen = Vec::new();
    names.retain(|n| {
        let new = !seen.contains(n);
        seen.push(n.clone());
        new
    });
    names
}

/// Whether `name` is a bare plugin name (what `plugin = …` takes), not a path: no separator.
pub fn is_bare_name(name: &str) -> bool {
    !name.is_empty() && !name.contains('/') && !name.contains(std::path::MAIN_SEPARATOR)
}

/// A library found by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    pub path: PathBuf,
    pub origin: SearchOrigin,
}

/// Looks for plugin `name` in `dirs`.
pub fn find_in(name: &str, dirs: &[SearchDir]) -> Option<Found> {
    let names = file_names(name);
    dirs.iter().find_map(|dir| {
        names.iter().find_map(|file| {
            let path = dir.path.join(file);
            path.is_file().then_some(Found {
                path,
                origin: dir.origin,
            })
        })
    })
}

/// Why a plugin name was not found: every folder searched, in words, with what to do.
pub fn not_found_message(name: &str, dirs: &[SearchDir]) -> String {
    let mut text = format!(
        "no library of plugin '{name}' ({}) in the plugin search path:",
        file_names(name).join(", ")
    );
    if dirs.is_empty() {
        text.push_str(" (no folder: set SERVOSCORE_PLUGIN_PATH)");
    }
    for dir in dirs {
        text.push_str(&format!("\n  {} ({})", dir.path.display(), dir.origin));
    }
    text
}

/// The help that goes with [`not_found_message`].
pub const NOT_FOUND_HELP: &str = "install the library with `servoscore plugins install <library>` (into the per-user folder), add its folder to SERVOSCORE_PLUGIN_PATH, or name the file with path = \"<library>\" (relative to the rig file); `servoscore plugins` lists the built-in names";

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(path: &Path, origin: SearchOrigin) -> SearchDir {
        SearchDir {
            path: path.to_path_buf(),
            origin,
        }
    }

    #[test]
    fn names_follow_the_platform_and_cargo() {
        let names = file_names("my-marimba");
        assert_eq!(
            names[0],
            format!(
                "{}my-marimba{}",
                std::env::consts::DLL_PREFIX,
                std::env::consts::DLL_SUFFIX
            )
        );
        assert!(names.iter().any(|n| n.contains("my_marimba")));
        // Without a `-` the cargo name is the first name: not tried twice.
        let plain = file_names("marimba");
        let mut unique = plain.clone();
        unique.dedup();
        assert_eq!(plain, unique);
        assert!(is_bare_name("marimba"));
        assert!(!is_bare_name("lib/marimba.so"));
        assert!(!is_bare_name(""));
    }

    #[test]
    fn the_first_folder_with_the_file_wins_and_misses_list_every_folder() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let file = |d: &Path, n: &str| {
            let p = d.join(n);
            std::fs::write(&p, b"not really a library").unwrap();
            p
        };
        let in_b = file(b.path(), &file_names("marimba")[1]);
        let dirs = [
            dir(a.path(), SearchOrigin::EnvPath),
            dir(b.path(), SearchOrigin::User),
        ];
        assert_eq!(
            find_in("marimba", &dirs),
            Some(Found {
                path: in_b,
                origin: SearchOrigin::User
            })
        );
        let in_a = file(a.path(), &file_names("marimba")[0]);
        assert_eq!(find_in("marimba", &dirs).unwrap().path, in_a);
        assert_eq!(find_in("vibraphone", &dirs), None);
        let message = not_found_message("vibraphone", &dirs);
        assert!(
            message.contains(&a.path().display().to_string()),
            "{message}"
        );
        assert!(
            message.contains(&b.path().display().to_string()),
            "{message}"
        );
        assert!(message.contains(PLUGIN_PATH_VAR), "{message}");
        assert!(message.contains("per-user"), "{message}");
    }
}
