//! `servoscore import`: a MIDI, ABC or MusicXML file's melody as a score you can read and edit.

use std::process::ExitCode;

use anyhow::{Context, Result};
use servoscore::SourceFile;
use servoscore_score::Transpose;
use servoscore_score::import::{self, Format};

use crate::args::ImportArgs;
use crate::common::instrument_range;
use crate::common::{print_stdout, write_file};
use crate::midi::{display_name, import_file, import_options};
use crate::{common, notation};

pub fn run(args: ImportArgs) -> Result<ExitCode> {
    let bytes = std::fs::read(&args.file)
        .with_context(|| format!("cannot read '{}'", args.file.display()))?;
    if !crate::midi::is_midi_bytes(&bytes)
        && let Some(format) = notation::sniff(&args.file, &bytes)
    {
        return run_notation(&args, &bytes, format);
    }
    if args.list {
        anyhow::bail!(
            "--list lists the tunes of an ABC file or the parts of a MusicXML file; '{}' is neither",
            args.file.display()
        );
    }
    let options = import_options(
        &args.midi,
        display_name(&args.file),
        Some(instrument_range(args.rig.as_deref())?),
        args.transpose.unwrap_or_default(),
    );
    let imported = import_file(&args.file, options)?;
    let m = &imported.melody;
    let parts: Vec<String> = m
        .chosen
        .iter()
        .map(|&(t, c)| format!("track {} channel {}", t + 1, c + 1))
        .collect();
    let summary = format!(
        "{} notes from {} ({} dropped, {} shortened by the skyline{})",
        imported.notes.len(),
        parts.join(", "),
        m.dropped,
        m.shortened,
        if m.transposed_by != 0 {
            format!("; transposed by {:+}", m.transposed_by)
        } else {
            String::new()
        }
    );
    deliver(&args, &imported.score, &summary)
}

/// Writes the imported score to `-o` (atomically) or standard output, saying what was read.
fn deliver(args: &ImportArgs, score: &str, summary: &str) -> Result<ExitCode> {
    match &args.output {
        Some(out) => {
            write_file(out, score.as_bytes())?;
            eprintln!(
                "imported {}: {summary}; wrote {}",
                args.file.display(),
                out.display()
            );
        }
        None => {
            eprintln!("imported {}: {summary}", args.file.display());
            print_stdout(score)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// An ABC or MusicXML file: `--list` its tunes or parts, or the chosen one as a score (moved
/// by `--transpose`: `auto` by the octaves that fit the rig's instrument, as the compiler
/// would).
fn run_notation(args: &ImportArgs, bytes: &[u8], format: Format) -> Result<ExitCode> {
    if args.list {
        print_stdout(&notation::list(&args.file, bytes, format)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut melody = notation::read_melody(&args.file, bytes, format, &args.midi)?;
    let semitones = match args.transpose.unwrap_or_default() {
        Transpose::None => 0,
        Transpose::Semitones(n) => n,
        Transpose::Auto => {
            let (timeline, _) = servoscore_score::notes(&SourceFile::new(
                display_name(&args.file),
                import::write(&melody),
            ));
            let info = common::instrument_of(args.rig.as_deref())?.describe();
            servoscore_score::keyframes::octave_shift_into_range(
                &timeline.notes,
                info.min_hz,
                info.max_hz,
            )
            .map_err(|miss| {
                anyhow::anyhow!(
                    "--transpose auto cannot fit {} on the {}: it spans {:.0} semitones, the instrument {:.1}",
                    melody.source,
                    info.name,
                    miss.highest_midi - miss.lowest_midi,
                    12.0 * (info.max_hz / info.min_hz).log2()
                )
            })?
        }
    };
    melody.transpose(semitones);
    let score = import::write(&melody);
    let notes = melody.pitches().count();
    let summary = format!(
        "{notes} notes from {}{}{}",
        melody.source,
        if melody.dropped.is_empty() {
            String::new()
        } else {
            format!(" (dropped: {})", melody.dropped.join("; "))
        },
        if semitones != 0 {
            format!("; transposed by {semitones:+}")
        } else {
            String::new()
        }
    );
    deliver(args, &score, &summary)
}
