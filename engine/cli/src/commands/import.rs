//! `servoscore import`: a MIDI file's melody as a score you can read and edit.

use std::process::ExitCode;

use anyhow::Result;

use crate::args::ImportArgs;
use crate::common::instrument_range;
use crate::common::{print_stdout, write_file};
use crate::midi::{display_name, import_file, import_options};

pub fn run(args: ImportArgs) -> Result<ExitCode> {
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
