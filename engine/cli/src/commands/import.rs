//! `servoscore import`: a MIDI file's melody as a score you can read and edit.

use std::process::ExitCode;

use anyhow::Result;
use servoscore_score::Transpose;
use servoscore_score::midi::{ImportOptions, smf};

use crate::args::{ImportArgs, PriorityArg};
use crate::common::instrument_range;
use crate::common::{print_stdout, write_file};
use crate::midi::{display_name, import_file};

pub fn run(args: ImportArgs) -> Result<ExitCode> {
    let options = ImportOptions {
        read: smf::ReadOptions {
            sequence: args.sequence,
            sustain: !args.no_sustain,
        },
        reduce: smf::ReduceOptions {
            track: args.track,
            channel: args.channel,
            include_drums: args.drums,
            priority: match args.priority {
                PriorityArg::Highest => smf::Priority::Highest,
                PriorityArg::Lowest => smf::Priority::Lowest,
                PriorityArg::Last => smf::Priority::Last,
            },
            transpose: match args.transpose.unwrap_or_default() {
                Transpose::None => smf::Transpose::None,
                Transpose::Auto => smf::Transpose::Auto,
                Transpose::Semitones(n) => smf::Transpose::Semitones(n),
            },
            range: Some(instrument_range(args.rig.as_deref())?),
        },
        file_name: display_name(&args.file),
    };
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
    match &args.output {
        Some(out) => {
            write_file(out, imported.score.as_bytes())?;
            eprintln!(
                "imported {}: {summary}; wrote {}",
                args.file.display(),
                out.display()
            );
        }
        None => {
            eprintln!("imported {}: {summary}", args.file.display());
            print_stdout(&imported.score)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
