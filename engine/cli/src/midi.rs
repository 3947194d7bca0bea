//! MIDI files wherever a score is accepted (`midi_source`, which `read_score` calls for a file
//! that starts as a MIDI file does, or is named `.mid`, `.midi`, `.kar` or `.rmi`), and the
//! reading `servoscore import` shares with it.

use std::path::Path;

use anyhow::{Context, Result};
use servoscore::SourceFile;
use servoscore_score::Transpose;
use servoscore_score::midi::{self, ImportOptions, smf};

use crate::args::{MidiArgs, PriorityArg};

/// True when `path` names a MIDI file by its extension.
pub fn is_midi(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()).is_some_and(|e| {
        matches!(
            e.to_ascii_lowercase().as_str(),
            "mid" | "midi" | "rmi" | "kar" | "smf"
        )
    })
}

/// True when `bytes` start as a MIDI file does: `MThd`, or RIFF with the form type `RMID`
/// (whatever the file is called: karaoke `.kar` files are Standard MIDI Files).
pub fn is_midi_bytes(bytes: &[u8]) -> bool {
    bytes.starts_with(b"MThd") || (bytes.starts_with(b"RIFF") && bytes.get(8..12) == Some(b"RMID"))
}

/// The import options of `args`, for a file called `file_name` and an instrument of `range`
/// (`None`: do not check the range, the compiler transposes and checks it).
pub fn import_options(
    args: &MidiArgs,
    file_name: String,
    range: Option<(f64, f64)>,
    transpose: Transpose,
) -> ImportOptions {
    ImportOptions {
        read: smf::ReadOptions {
            sequence: args.sequence,
            sustain: !args.no_sustain,
        },
        reduce: smf::ReduceOptions {
            track: args.track,
            channel: args.channel,
            include_drums: args.drums,
            priority: priority(args.priority),
            transpose: match transpose {
                Transpose::None => smf::Transpose::None,
                Transpose::Auto => smf::Transpose::Auto,
                Transpose::Semitones(n) => smf::Transpose::Semitones(n),
            },
            range,
        },
        file_name,
    }
}

/// Reads and imports `path`, printing every warning to standard error.
pub fn import_file(path: &Path, options: ImportOptions) -> Result<midi::Imported> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read '{}'", path.display()))?;
    import_bytes(path, &bytes, options)
}

/// Imports `bytes`, read from `path`, printing every warning to standard error (also those of
/// a file that then cannot be imported: they say what was wrong with it).
pub fn import_bytes(path: &Path, bytes: &[u8], options: ImportOptions) -> Result<midi::Imported> {
    let imported = midi::import_reporting(bytes, &options).map_err(|failure| {
        for w in &failure.warnings {
            eprintln!("warning: {}: {w}", path.display());
        }
        let e = failure.error;
        anyhow::anyhow!(
            "'{}' cannot be imported: {e}{}",
            path.display(),
            match e {
                smf::MidiError::NotMidi { .. } | smf::MidiError::BadRiff { .. } =>
                    "\n  help: servoscore reads Standard MIDI Files (.mid, .midi, .kar) and RIFF .rmi",
                smf::MidiError::ZeroDivision
                | smf::MidiError::ZeroTicksPerFrame { .. }
                | smf::MidiError::ShortHeader { .. }
                | smf::MidiError::BadFps { .. }
                | smf::MidiError::BadFormat { .. }
                | smf::MidiError::NoTracks =>
                    "\n  help: the file is damaged; export it again from the program that made it",
                _ => "",
            }
        )
    })?;
    for w in &imported.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(imported)
}

/// A MIDI file (`bytes`, read from `path`) as a score: the score text `import` would write
/// with `options`.
pub fn midi_source(path: &Path, bytes: &[u8], options: ImportOptions) -> Result<SourceFile> {
    let imported = import_bytes(path, bytes, options)?;
    Ok(SourceFile::new(
        format!("{} (as imported)", path.display()),
        imported.score,
    ))
}

pub fn display_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// `--priority` as the importers take it (MIDI's skyline, ABC's and MusicXML's chords).
pub fn priority(arg: PriorityArg) -> smf::Priority {
    match arg {
        PriorityArg::Highest => smf::Priority::Highest,
        PriorityArg::Lowest => smf::Priority::Lowest,
        PriorityArg::Last => smf::Priority::Last,
    }
}
