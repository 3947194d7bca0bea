//! What several commands share, each in one place: reading scores, rigs, instruments, gains
//! and model files; rendering diagnostics; writing files and standard output; Ctrl-C.

use std::path::Path;
use std::process::ExitCode;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use servoscore::rig::{Rig, RigError};
use servoscore::studies::identify::ModelFile;
use servoscore::{Diagnostic, SourceFile};
use servoscore_plugin_sdk::{Gains, Instrument};
use servoscore_score::CompileOptions;

use crate::args::{Common, MidiArgs};
use crate::{midi, notation};

/// The compile options `--transpose` and `--strict` give.
pub fn compile_options(common: &Common) -> CompileOptions {
    CompileOptions {
        transpose: common.transpose.unwrap_or_default(),
        strict: common.strict,
    }
}

/// A score file as text (a MIDI file is imported first, as `servoscore import` would, into the
/// range of the instrument of `rig_path`'s rig, the built-in one without).
pub fn read_source(path: &Path, rig_path: Option<&Path>) -> Result<SourceFile> {
    read_score(path, rig_path, &MidiArgs::default(), false)
}

/// [`read_source`] with the MIDI, ABC and MusicXML options of the command line. A file is MIDI when it
/// starts as one (`MThd`, RIFF `RMID`) or is named so (`.mid`, `.midi`, `.kar`, `.rmi`): it is
/// imported with `midi`; a file whose content is ABC or MusicXML is imported with
/// `midi.notation`; with `transposing` (the compiler transposes the notes, `--transpose`)
/// the import leaves the range check to the compiler, which checks the transposed notes.
pub fn read_score(
    path: &Path,
    rig_path: Option<&Path>,
    midi_args: &MidiArgs,
    transposing: bool,
) -> Result<SourceFile> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read '{}'", path.display()))?;
    if midi::is_midi_bytes(&bytes) || midi::is_midi(path) {
        let range = if transposing {
            None
        } else {
            Some(instrument_range(rig_path)?)
        };
        let options = midi::import_options(
            midi_args,
            midi::display_name(path),
            range,
            servoscore_score::Transpose::None,
        );
        return midi::midi_source(path, &bytes, options);
    }
    if let Some(format) = notation::sniff(path, &bytes) {
        return notation::notation_source(path, &bytes, format, midi_args);
    }
    for (given, a_kind, kind) in [
        (midi_args.given(), "a MIDI", "MIDI"),
        (
            midi_args.notation.given_but_not_for(None),
            "an ABC or MusicXML",
            "ABC and MusicXML",
        ),
    ] {
        if !given.is_empty() {
            eprintln!(
                "warning: {} is not {a_kind} file: {} apply only to {kind} files",
                path.display(),
                given.join(", ")
            );
        }
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "'{}' is not UTF-8 text (invalid byte at offset {}); save it as UTF-8",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })?;
    Ok(SourceFile::new(path.display().to_string(), text))
}

/// The score's name for output folders and titles: its file name without the extension.
pub fn score_name(path: &Path) -> String {
    path.file_stem()
        .map_or("score".to_string(), |s| s.to_string_lossy().into_owned())
}

/// A rig error as every command shows it: with the file, line and column where there is one.
pub fn rig_error(e: &RigError) -> anyhow::Error {
    anyhow::anyhow!("invalid rig\n{}", e.render())
}

/// The rig from `--rig`, or the built-in simulated one.
pub fn rig(path: Option<&Path>) -> Result<Rig> {
    match path {
        Some(path) => Rig::load(path).map_err(|e| rig_error(&e)),
        None => Ok(Rig::builtin()),
    }
}

/// The instrument of `rig_path`'s rig (the built-in rig's without), with the rig's calibration.
pub fn instrument_of(rig_path: Option<&Path>) -> Result<Box<dyn Instrument>> {
    rig(rig_path)?
        .instrument(None)
        .map_err(|e| anyhow::anyhow!("{}", e.render()))
}

/// The range of the rig's instrument as MIDI numbers (its nominal map), for a MIDI import's
/// transposition and range warnings.
pub fn instrument_range(rig_path: Option<&Path>) -> Result<(f64, f64)> {
    let info = instrument_of(rig_path)?.describe();
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    Ok((
        servoscore_plugin_sdk::pitch::hz_to_midi(info.min_hz, a4),
        servoscore_plugin_sdk::pitch::hz_to_midi(info.max_hz, a4),
    ))
}

/// The rig's instrument; `--calibration` overrides the rig's calibration.
pub fn instrument(common: &Common) -> Result<Box<dyn Instrument>> {
    rig(common.rig.as_deref())?
        .instrument(common.calibration.as_deref())
        .map_err(|e| match e {
            RigError::Invalid { .. } => anyhow::anyhow!("invalid calibration file\n{}", e.render()),
            other => anyhow::anyhow!("{}", other.render()),
        })
}

/// A TOML syntax or shape error in `path` (holding `text`), rendered with its line and column
/// (through the library's one TOML diagnostic, [`servoscore::files::toml_diagnostic`]).
pub fn toml_error(what: &str, path: &Path, text: &str, e: &toml::de::Error) -> anyhow::Error {
    let source = SourceFile::new(path.display().to_string(), text.to_string());
    let d = servoscore::files::toml_diagnostic(e, what, &format!("fix the {what}'s TOML"));
    anyhow::anyhow!("invalid {what}\n{}", source.render(&d))
}

/// Exit status 1 when something failed, else 0.
pub fn exit_status(failed: bool) -> ExitCode {
    if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// Reads a gains file for `rig`: a joint the rig's arm does not have, or a prefilter that
/// cannot be used, is an error at that joint in the file.
pub fn read_gains_for_rig(path: &Path, rig: &Rig) -> Result<Gains> {
    let joints: Vec<&str> = rig
        .arm
        .model
        .joints
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    servoscore::files::read_gains_for(path, &joints, &rig.name).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Reads a joint model file (`servoscore identify` writes them); errors with line and column.
pub fn read_model(path: &Path) -> Result<ModelFile> {
    let source = read_source(path, None)?;
    ModelFile::parse(&source)
        .map_err(|d| anyhow::anyhow!("invalid model file\n{}", source.render(&d)))
}

/// Shows at most this many diagnostics per file; the rest are counted.
const MAX_SHOWN: usize = 200;

/// A score's diagnostics on standard error, at most [`MAX_SHOWN`] of them.
pub fn report(source: &SourceFile, diagnostics: &[Diagnostic]) {
    for d in diagnostics.iter().take(MAX_SHOWN) {
        eprintln!("{}", source.render(d));
    }
    if diagnostics.len() > MAX_SHOWN {
        let hidden = &diagnostics[MAX_SHOWN..];
        let errors = hidden.iter().filter(|d| d.is_error()).count();
        eprintln!(
            "… and {} more in {} ({errors} errors, {} warnings): fix the first ones and check again",
            hidden.len(),
            source.name(),
            hidden.len() - errors
        );
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    servoscore::files::write_atomic(path, bytes)
        .with_context(|| format!("cannot write '{}'", path.display()))
}

/// Writes what `write` writes to `path` atomically, as it writes it.
pub fn write_file_with(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<()> {
    servoscore::files::write_atomic_with(path, write)
        .with_context(|| format!("cannot write '{}'", path.display()))
}

/// Writes `bytes` to `path` atomically; an error names what the file is.
pub fn write_file_as(what: &str, path: &Path, bytes: &[u8]) -> Result<()> {
    servoscore::files::write_atomic(path, bytes)
        .with_context(|| format!("cannot write the {what} '{}'", path.display()))
}

/// `text` on standard output; a reader that stops early (`| head`) is not an error.
pub fn print_stdout(text: &str) -> Result<()> {
    stream_stdout(|out| out.write_all(text.as_bytes()))
}

/// What `write` writes, on standard output through a buffer, as it writes it; a reader that
/// stops early (`| head`) is not an error.
pub fn stream_stdout(
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::BufWriter::with_capacity(1 << 16, std::io::stdout().lock());
    match write(&mut out).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(e).context("cannot write to standard output")
        }
        _ => Ok(()),
    }
}

/// The gains as a table on standard error, then what each joint's design says: ωm and what
/// bound it, whether the matching is exact (c1..c3 against δ1..δ3) or an integral floor gave
/// it up, and the prefilter the engine applies.
pub fn print_gains(gains: &Gains) {
    eprintln!(
        "{:<14} {:>10} {:>11} {:>10} {:>10} {:>10} {:>8}",
        "joint", "kp", "ki", "kd", "ff vel", "ff acc", "lag ms"
    );
    for g in &gains.joints {
        eprintln!(
            "{:<14} {:>10.4} {:>11.7} {:>10.3} {:>10.2} {:>10.2} {:>8.2}",
            g.joint,
            g.kp,
            g.ki,
            g.kd,
            g.feedforward_velocity,
            g.feedforward_acceleration,
            g.lag_s * 1000.0
        );
    }
    if gains.joints.iter().all(|g| g.design.is_none()) {
        return;
    }
    eprintln!(
        "{:<14} {:>9} {:<32} {:<40} {}",
        "joint", "ωm rad/s", "matching", "c1..c3 (δ1..δ3)", "ωm bound by"
    );
    for g in &gains.joints {
        let Some(d) = &g.design else {
            continue;
        };
        let exact = d
            .loop_moments
            .iter()
            .zip(&d.reference_moments)
            // Exact to the numbers' precision: c3 = 1/ωm³ is 3.7e-8 at ωm = 300 rad/s, and a
            // prefiltered loop's c3 comes out within 1e-7 of it, relatively.
            .all(|(c, r)| (c - r).abs() <= 1e-6 * r.abs());
        let matching = match (d.integral_floor_s, exact) {
            (Some(s), true) => format!("exact, Ki ≥ Kp/{s} s + prefilter"),
            (Some(s), false) => format!("Ki ≥ Kp/{s} s: moments lost"),
            (None, true) if g.prefilter.is_some() => "exact + prefilter".to_string(),
            (None, true) => "exact".to_string(),
            (None, false) => "partial".to_string(),
        };
        let moments = format!(
            "{:.4e} {:.4e} {:.4e}{}",
            d.loop_moments[0],
            d.loop_moments[1],
            d.loop_moments[2],
            if exact {
                String::new()
            } else {
                format!(
                    " ({:.3e} {:.3e} {:.3e})",
                    d.reference_moments[0], d.reference_moments[1], d.reference_moments[2]
                )
            }
        );
        eprintln!(
            "{:<14} {:>9.3} {:<32} {:<40} {}",
            g.joint,
            d.wm_rad_s,
            matching,
            moments,
            d.wm_bound.as_deref().unwrap_or("given (--wm)")
        );
    }
    if let Some(d) = gains.joints.iter().find_map(|g| g.design.as_ref()) {
        eprintln!("structure {}", d.structure);
    }
    if gains.joints.iter().any(|g| g.prefilter.is_some()) {
        eprintln!(
            "the goals go through each joint's prefilter (in the gains file) before they are sent"
        );
    }
}

/// Set by Ctrl-C (see [`catch_ctrl_c`]).
static INTERRUPT: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C handler that sets the interrupt flag, once per process; an error says
/// why Ctrl-C will not set it.
pub fn catch_ctrl_c() -> Result<(), String> {
    static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| INTERRUPT.store(true, Ordering::Relaxed))
                .map_err(|e| e.to_string())
        })
        .clone()
}

/// True once Ctrl-C was pressed.
pub fn interrupted() -> bool {
    INTERRUPT.load(Ordering::Relaxed)
}

/// The Ctrl-C flag: set, a run stops safely (the finger is lifted) instead of the engine being
/// killed with the arm wherever it is.
pub fn interrupt_flag() -> &'static AtomicBool {
    if let Err(e) = catch_ctrl_c() {
        log::warn!(target: "servoscore", "Ctrl-C will not stop the run safely: {e}");
    }
    &INTERRUPT
}
