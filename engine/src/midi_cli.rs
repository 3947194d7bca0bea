//! `servoscore import` and `servoscore export`, and MIDI files wherever a score is accepted.
//! (Being written: see issue 7.)

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Result;
use servoscore::SourceFile;

#[derive(clap::Args)]
pub struct ImportArgs {
    /// The MIDI file.
    #[arg(value_name = "MIDI")]
    pub file: PathBuf,
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// The score file.
    #[arg(value_name = "SCORE")]
    pub file: PathBuf,
}

/// True when `path` names a MIDI file (by extension).
pub fn is_midi(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "mid" | "midi" | "rmi"))
}

/// A MIDI file read as a score: the score text `import` would write.
pub fn read_midi_source(path: &Path) -> Result<SourceFile> {
    anyhow::bail!("'{}': MIDI import is not built yet", path.display())
}

pub fn import(args: ImportArgs) -> Result<ExitCode> {
    read_midi_source(&args.file).map(|_| ExitCode::SUCCESS)
}

pub fn export(args: ExportArgs) -> Result<ExitCode> {
    anyhow::bail!("'{}': MIDI export is not built yet", args.file.display())
}
