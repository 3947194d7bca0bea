//! ABC files wherever a score is accepted (`abc_source`, which `read_score` calls for a file
//! whose content is ABC), and the reading `servoscore import` shares with it.

use std::path::Path;

use anyhow::Result;
use servoscore::SourceFile;
use servoscore_score::import::{self, Format, Melody, abc};

use crate::args::AbcArgs;
use crate::midi::display_name;

/// What the content of `bytes` (read from `path`) is, when it is a format `import` reads or
/// knows of: ABC, or MusicXML (which is not read yet, and is said so).
pub fn sniff(path: &Path, bytes: &[u8]) -> Option<Format> {
    import::sniff(bytes, &display_name(path))
}

/// The text of an ABC file: UTF-8, or Latin-1 (most older collections), never refused.
pub fn text_of(bytes: &[u8]) -> String {
    match std::str::from_utf8(bytes) {
        Ok(text) => text.to_string(),
        Err(_) => bytes.iter().map(|&b| char::from(b)).collect(),
    }
}

/// The chosen tune and voice of the ABC file `path` (its `text`), printing its warnings to
/// standard error with the file's name.
pub fn read_melody(path: &Path, text: &str, args: &AbcArgs) -> Result<Melody> {
    let options = abc::AbcOptions {
        tune: args.tune.clone(),
        voice: args.voice.clone(),
        file_name: display_name(path),
    };
    let melody = abc::read(text, &options)
        .map_err(|e| anyhow::anyhow!("'{}' cannot be imported: {e}", path.display()))?;
    for w in &melody.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(melody)
}

/// An ABC file (`bytes`, read from `path`) as a score: the score text `import` would write.
pub fn abc_source(path: &Path, bytes: &[u8], args: &AbcArgs) -> Result<SourceFile> {
    let melody = read_melody(path, &text_of(bytes), args)?;
    Ok(SourceFile::new(
        format!("{} (as imported)", path.display()),
        import::write(&melody),
    ))
}

/// The tunes of an ABC file, a line each: X: number, title, and the line it starts on.
pub fn list(text: &str) -> String {
    let mut out = String::new();
    for t in abc::tunes(text) {
        let number = if t.number.is_empty() {
            "(no X:)".to_string()
        } else {
            format!("X:{}", t.number)
        };
        out.push_str(&format!("{number:<8} line {:<6} {}\n", t.line, t.title));
    }
    out
}

/// The error for a MusicXML file: not read yet, and what to do meanwhile.
pub fn musicxml_not_read(path: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "'{}' is MusicXML, which servoscore does not read yet\n  help: export the part as MIDI (.mid) or ABC from the notation program; servoscore reads both",
        path.display()
    )
}
