//! ABC and MusicXML files wherever a score is accepted (`notation_source`, which `read_score`
//! calls for a file whose content is one of them), and the reading `servoscore import` shares
//! with it.

use std::path::Path;

use anyhow::Result;
use servoscore::SourceFile;
use servoscore_score::import::{self, Format, Melody, abc, musicxml};

use crate::args::MidiArgs;
use crate::midi::display_name;

/// What the content of `bytes` (read from `path`) is, when it is a format `import` reads:
/// ABC, MusicXML or compressed MusicXML.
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

/// The MusicXML text of a `.musicxml` or `.mxl` file.
fn musicxml_text(path: &Path, bytes: &[u8], format: Format) -> Result<String> {
    if format == Format::Mxl {
        musicxml::unpack_mxl(bytes)
    } else {
        musicxml::text_of(bytes)
    }
    .map_err(|e| anyhow::anyhow!("'{}' cannot be imported: {e}", path.display()))
}

/// The chosen tune or part and voice of the ABC or MusicXML file `path` (its `bytes`, of
/// `format`), printing its warnings to standard error with the file's name.
pub fn read_melody(
    path: &Path,
    bytes: &[u8],
    format: Format,
    midi_args: &MidiArgs,
) -> Result<Melody> {
    let args = &midi_args.notation;
    // `--priority` chooses a chord's note here too; the rest of MIDI's options do not apply.
    let midi_only: Vec<&str> = midi_args
        .given()
        .into_iter()
        .filter(|o| *o != "--priority")
        .collect();
    if !midi_only.is_empty() {
        eprintln!(
            "warning: {} is not a MIDI file: {} apply only to MIDI files",
            path.display(),
            midi_only.join(", ")
        );
    }
    let given = args.given_but_not_for(Some(format));
    if !given.is_empty() {
        eprintln!(
            "warning: {} is {}: {} do not apply to it",
            path.display(),
            if format == Format::Abc {
                "an ABC file"
            } else {
                "a MusicXML file"
            },
            given.join(", ")
        );
    }
    let melody = match format {
        Format::Abc => abc::read(
            &text_of(bytes),
            &abc::AbcOptions {
                tune: args.tune.clone(),
                voice: args.voice.clone(),
                file_name: display_name(path),
                priority: crate::midi::priority(midi_args.priority),
            },
        ),
        Format::MusicXml | Format::Mxl => musicxml::read(
            &musicxml_text(path, bytes, format)?,
            &musicxml::MusicXmlOptions {
                part: args.part.clone(),
                voice: args.voice.clone(),
                staff: args.staff,
                file_name: display_name(path),
                priority: crate::midi::priority(midi_args.priority),
            },
        ),
    }
    .map_err(|e| anyhow::anyhow!("'{}' cannot be imported: {e}", path.display()))?;
    for w in &melody.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(melody)
}

/// An ABC or MusicXML file (`bytes`, read from `path`) as a score: the score text `import`
/// would write.
pub fn notation_source(
    path: &Path,
    bytes: &[u8],
    format: Format,
    midi_args: &MidiArgs,
) -> Result<SourceFile> {
    let melody = read_melody(path, bytes, format, midi_args)?;
    Ok(SourceFile::new(
        format!("{} (as imported)", path.display()),
        import::write(&melody),
    ))
}

/// What a file holds, a line each: an ABC file's tunes (X: number, title, the line it starts
/// on), a MusicXML file's parts (place, id, name, notes).
pub fn list(path: &Path, bytes: &[u8], format: Format) -> Result<String> {
    let mut out = String::new();
    if format == Format::Abc {
        for t in abc::tunes(&text_of(bytes)) {
            let number = if t.number.is_empty() {
                "(no X:)".to_string()
            } else {
                format!("X:{}", t.number)
            };
            out.push_str(&format!("{number:<8} line {:<6} {}\n", t.line, t.title));
        }
        return Ok(out);
    }
    let parts = musicxml::parts(&musicxml_text(path, bytes, format)?)
        .map_err(|e| anyhow::anyhow!("'{}' cannot be read: {e}", path.display()))?;
    for (i, p) in parts.iter().enumerate() {
        out.push_str(&format!(
            "{:<3} {:<8} {:>6} notes  {}\n",
            i + 1,
            p.id,
            p.notes,
            p.name
        ));
    }
    Ok(out)
}
