//! Files: writing them so that a crash or a full disk never leaves a half-written file behind
//! ([`write_atomic`]), reading the gains files a user hands in ([`read_gains`]), a TOML error as
//! a diagnostic at its line and column ([`toml_diagnostic`]), and the date files are stamped
//! with ([`utc_now`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use servoscore_plugin_sdk::Gains;
use servoscore_score::{Diagnostic, SourceFile};

/// Writes `contents` to `path` atomically: into a temporary file in the same folder, flushed to
/// disk, then renamed over `path`.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |out| out.write_all(contents))
}

/// [`write_atomic`] of what `write` writes, as it writes it (through a buffer): a large output
/// is never held in memory whole. Nothing replaces `path` when `write` fails.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    // The temporary file is private (0600); the result gets the permissions of the file it
    // replaces, or the usual ones of a new file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path).map_or(0o644, |m| m.permissions().mode());
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(mode))?;
    }
    {
        let mut out = std::io::BufWriter::with_capacity(1 << 16, tmp.as_file_mut());
        write(&mut out)?;
        out.flush()?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// The current time as RFC 3339 UTC, to the second.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// A TOML syntax or type error in a file of kind `what` ("rig file", "gains file", …) as a
/// diagnostic at its span, with `help` for what the file should hold. The one way every TOML
/// file the engine reads reports its errors, so they all name the file, line and column.
pub fn toml_diagnostic(error: &toml::de::Error, what: &str, help: &str) -> Diagnostic {
    Diagnostic::error(
        error.span().unwrap_or(0..0),
        format!("{what}: {}", error.message().trim()),
    )
    .with_help(help)
}

/// Why a gains file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GainsFileError {
    #[error("cannot read the gains file '{}': {reason}", path.display())]
    Read { path: PathBuf, reason: String },
    #[error("invalid gains file\n{}", file.render(diagnostic))]
    Invalid {
        file: SourceFile,
        diagnostic: Box<Diagnostic>,
    },
}

/// Reads a gains file (what `servoscore tune` writes); its errors name the file, line and
/// column.
pub fn read_gains(path: &Path) -> Result<Gains, GainsFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| GainsFileError::Read {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    toml::from_str(&text).map_err(|e| GainsFileError::Invalid {
        diagnostic: Box::new(toml_diagnostic(
            &e,
            "gains file",
            "a gains file lists [[joints]] tables with joint = \"l_arm_joint1\", kp, ki, kd (controller units: the register value / 128, / 65536, / 16)",
        )),
        file: SourceFile::new(path.display().to_string(), text),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_streamed_write_that_fails_leaves_the_file_it_would_replace() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        std::fs::write(&path, "before\n").unwrap();
        // More than the buffer holds is written before the failure, so some reached the
        // temporary file.
        let err = write_atomic_with(&path, |out| {
            out.write_all(&vec![b'x'; 1 << 17])?;
            Err(std::io::Error::other("the writer gave up"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "the writer gave up");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "before\n");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "a temporary file was left behind: {left:?}");
        // One that succeeds replaces it with everything written, in order.
        write_atomic_with(&path, |out| {
            for i in 0..100_000 {
                writeln!(out, "{i}")?;
            }
            Ok(())
        })
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 100_000);
        assert_eq!(text.lines().last(), Some("99999"));
    }
}
