//! MIDI files wherever a score is accepted (`read_midi_source`, which `read_source` calls for
//! `.mid`, `.midi` and `.rmi` paths), and the reading `servoscore import` shares with it.

use std::path::Path;

use anyhow::{Context, Result};
use servoscore::SourceFile;
use servoscore_score::midi::{self, ImportOptions, smf};

/// True when `path` names a MIDI file (by extension).
pub fn is_midi(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "mid" | "midi" | "rmi"))
}

/// Reads and imports `path`, printing every warning to standard error.
pub fn import_file(path: &Path, options: ImportOptions) -> Result<midi::Imported> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read '{}'", path.display()))?;
    let imported = midi::import(&bytes, &options).map_err(|e| {
        anyhow::anyhow!(
            "'{}' cannot be imported: {e}{}",
            path.display(),
            match e {
                smf::MidiError::NotMidi { .. } | smf::MidiError::BadRiff { .. } =>
                    "\n  help: servoscore reads Standard MIDI Files (.mid, .midi) and RIFF .rmi",
                smf::MidiError::ZeroDivision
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

/// A MIDI file read as a score: the score text `import` would write (default options) for an
/// instrument of `range` (MIDI numbers).
pub fn read_midi_source(path: &Path, range: (f64, f64)) -> Result<SourceFile> {
    let options = ImportOptions {
        reduce: smf::ReduceOptions {
            range: Some(range),
            ..smf::ReduceOptions::default()
        },
        file_name: display_name(path),
        ..ImportOptions::default()
    };
    let imported = import_file(path, options)?;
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
