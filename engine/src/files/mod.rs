//! Files: writing them so that a crash or a full disk never leaves a half-written file behind
//! ([`write_atomic`]), reading the gains files a user hands in ([`read_gains`]), a TOML error as
//! a diagnostic at its line and column ([`toml_diagnostic`]), TOML written for people to read
//! ([`toml_for_people`]), and the date files are stamped with ([`utc_now`]).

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
    // A device or a pipe (`-o /dev/null`, `-o /dev/stdout`, a FIFO) is written to, never
    // replaced: renaming a file over it would put a regular file in its place (as root, even
    // over /dev/null, which every program on the machine then reads from and writes into).
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
        let mut file = std::fs::OpenOptions::new().write(true).open(path)?;
        let mut out = std::io::BufWriter::with_capacity(1 << 16, &mut file);
        write(&mut out)?;
        return out.flush();
    }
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

/// `value` as TOML with its numbers written for people: a value below 1e-4 or from 1e15 up in
/// exponent notation (`1.050547036432331e-77`, not a decimal point followed by 77 zeros), as
/// TOML allows; the value read back is the same bit for bit. The one way the engine writes the
/// TOML files a user keeps (models, gains).
pub fn toml_for_people<T: serde::Serialize + ?Sized>(
    value: &T,
) -> Result<String, toml::ser::Error> {
    let text = toml::to_string(value)?;
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        out.push_str(&readable_line(line).unwrap_or_else(|| line.to_string()));
        out.push('\n');
    }
    Ok(out)
}

/// A `key = number` or `key = [numbers]` line with its numbers readable, or `None` to keep it.
fn readable_line(line: &str) -> Option<String> {
    let (key, value) = line.split_once(" = ")?;
    if key.contains('"') || key.contains('\'') {
        return None;
    }
    let readable = match value.strip_prefix('[').and_then(|v| v.strip_suffix(']')) {
        Some(items) => {
            let items: Vec<String> = items
                .split(", ")
                .map(|item| readable_number(item).or_else(|| number(item).map(|_| item.into())))
                .collect::<Option<_>>()?;
            format!("[{}]", items.join(", "))
        }
        None => readable_number(value)?,
    };
    Some(format!("{key} = {readable}"))
}

/// A TOML float literal's value (integers, strings and the rest: `None`).
fn number(text: &str) -> Option<f64> {
    let float = text.contains(['.', 'e', 'E']) && !text.contains(['"', '\'', 'n', 'i']);
    float.then(|| text.parse().ok()).flatten()
}

/// A float that reads better in exponent notation, so written; `None` to keep it as it is.
fn readable_number(text: &str) -> Option<String> {
    let x = number(text)?;
    let awkward = x != 0.0 && x.is_finite() && (x.abs() < 1e-4 || x.abs() >= 1e15);
    awkward.then(|| format!("{x:e}"))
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

/// Reads a gains file for an arm whose joints are `joints` (of rig `rig`): as [`read_gains`],
/// and each joint the file names must be one of them and its prefilter usable, or the error
/// points at that joint's name in the file. So a gains file for another arm is refused when it
/// is read, before anything is planned or moved.
pub fn read_gains_for(path: &Path, joints: &[&str], rig: &str) -> Result<Gains, GainsFileError> {
    let (gains, text) = read_gains_and_text(path)?;
    let place = |joint: &str| quoted_span(&text, joint);
    let invalid = |diagnostic: Diagnostic| GainsFileError::Invalid {
        diagnostic: Box::new(diagnostic),
        file: SourceFile::new(path.display().to_string(), text.clone()),
    };
    for g in &gains.joints {
        if !joints.contains(&g.joint.as_str()) {
            return Err(invalid(
                Diagnostic::error(
                    place(&g.joint),
                    format!("gains file: joint '{}' is not a joint of rig '{rig}'", g.joint),
                )
                .with_help(format!(
                    "its joints are {}; tune for this rig (servoscore tune --model <its model>) or give its own gains file",
                    joints.join(", ")
                )),
            ));
        }
        if let Some(problem) = g.prefilter.as_ref().and_then(|f| f.problem()) {
            return Err(invalid(
                Diagnostic::error(
                    place(&g.joint),
                    format!("gains file: joint '{}': its prefilter: {problem}", g.joint),
                )
                .with_help(
                    "tune the joint again (servoscore tune) or remove its [joints.prefilter]",
                ),
            ));
        }
    }
    Ok(gains)
}

/// Reads a gains file (what `servoscore tune` writes); its errors name the file, line and
/// column.
pub fn read_gains(path: &Path) -> Result<Gains, GainsFileError> {
    read_gains_and_text(path).map(|(gains, _)| gains)
}

/// The span of the first `"name"` (with its quotes) in a TOML file's `text`, or 0..0: where a
/// diagnostic about the table that names it points.
pub fn quoted_span(text: &str, name: &str) -> std::ops::Range<usize> {
    let needle = format!("\"{name}\"");
    text.find(&needle).map_or(0..0, |at| at..at + needle.len())
}

/// [`read_gains`], and the file's text for diagnostics about what it holds.
fn read_gains_and_text(path: &Path) -> Result<(Gains, String), GainsFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| GainsFileError::Read {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    match toml::from_str(&text) {
        Ok(gains) => Ok((gains, text)),
        Err(e) => Err(GainsFileError::Invalid {
            diagnostic: Box::new(toml_diagnostic(
                &e,
                "gains file",
                "a gains file lists [[joints]] tables with joint = \"l_arm_joint1\", kp, ki, kd (controller units: the register value / 128, / 65536, / 16)",
            )),
            file: SourceFile::new(path.display().to_string(), text),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn a_pipe_is_written_to_not_replaced() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("out.fifo");
        let c_path = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path; mkfifo only creates the node.
        assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
        // The reader opens first, without blocking, so that the writer's open succeeds (and a
        // writer that replaced the pipe would leave it with nothing, not hanging).
        use std::io::Read;
        use std::os::unix::fs::OpenOptionsExt;
        let mut reader = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&fifo)
            .unwrap();
        write_atomic(&fifo, b"every note\n").unwrap();
        let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
        assert!(kind.is_fifo(), "{kind:?}");
        let mut got = Vec::new();
        reader.read_to_end(&mut got).unwrap();
        assert_eq!(got, b"every note\n");
        // A regular file is still replaced whole, by a rename.
        let file = dir.path().join("out.json");
        std::fs::write(&file, b"old").unwrap();
        write_atomic(&file, b"new").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
    }

    #[test]
    fn a_gains_file_for_another_arm_is_refused_at_its_joint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gains.toml");
        std::fs::write(
            &path,
            "[[joints]]\njoint = \"l_arm_joint1\"\nkp = 1.0\nki = 0.0\nkd = 0.0\n\n[[joints]]\njoint = \"r_arm_joint1\"\nkp = 1.0\nki = 0.0\nkd = 0.0\n",
        )
        .unwrap();
        let e = read_gains_for(&path, &["l_arm_joint1", "l_arm_joint2"], "sim").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("joint 'r_arm_joint1' is not a joint of rig 'sim'"),
            "{text}"
        );
        assert!(text.contains(":8:9"), "the line of the joint: {text}");
        assert!(text.contains("l_arm_joint1, l_arm_joint2"), "{text}");
        assert!(read_gains_for(&path, &["l_arm_joint1", "r_arm_joint1"], "sim").is_ok());
        std::fs::write(
            &path,
            "[[joints]]\njoint = \"l_arm_joint1\"\nkp = 1.0\nki = 1.0\nkd = 0.0\n[joints.prefilter]\nnumerator = [2.0]\ndenominator = [1.0, 0.1]\n",
        )
        .unwrap();
        let e = read_gains_for(&path, &["l_arm_joint1"], "sim")
            .unwrap_err()
            .to_string();
        assert!(e.contains("F(0) = 1") && e.contains(":2:"), "{e}");
    }

    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Joint {
        joint: String,
        a: f64,
        b: f64,
        c: f64,
        big: f64,
        poles: Vec<f64>,
        samples: u32,
    }

    /// What an identified wrist joint once wrote: b = 0.0000…00001050547036432331 (77 zeros).
    #[test]
    fn tiny_and_huge_numbers_are_written_with_an_exponent_and_read_back_the_same() {
        let joint = Joint {
            joint: "l_arm_joint5 = x".into(),
            a: 199.96,
            b: 1.050547036432331e-77,
            c: -0.00001234,
            big: 3.5e20,
            poles: vec![-1.0e-9, 2.5, 0.0],
            samples: 12,
        };
        let text = toml_for_people(&joint).unwrap();
        assert!(text.contains("b = 1.050547036432331e-77\n"), "{text}");
        assert!(text.contains("c = -1.234e-5\n"), "{text}");
        assert!(text.contains("big = 3.5e20\n"), "{text}");
        assert!(text.contains("a = 199.96\n"), "{text}");
        assert!(text.contains("poles = [-1e-9, 2.5, 0.0]\n"), "{text}");
        assert!(text.contains("joint = \"l_arm_joint5 = x\"\n"), "{text}");
        assert!(text.contains("samples = 12\n"), "{text}");
        assert!(text.lines().all(|l| l.len() < 60), "{text}");
        let back: Joint = toml::from_str(&text).unwrap();
        assert_eq!(back, joint);
    }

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
