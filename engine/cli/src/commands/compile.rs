//! `servoscore compile`: a score's notes and keyframes, as JSON or a table.

use std::process::ExitCode;

use anyhow::Result;
use servoscore_score::output;

use crate::args::{CompileArgs, Format};
use crate::common::{compile_options, instrument, print_stdout, read_score, report, write_file};

pub fn run(args: CompileArgs) -> Result<ExitCode> {
    let mut instrument = instrument(&args.common)?;
    let source = read_score(
        &args.file,
        args.common.rig.as_deref(),
        &args.common.midi,
        args.common.transpose.is_some(),
    )?;
    let outcome =
        servoscore_score::compile(&source, &mut *instrument, compile_options(&args.common));
    report(&source, &outcome.diagnostics);
    let Some(compiled) = outcome.compiled else {
        return Ok(ExitCode::from(1));
    };
    let text = match args.format {
        Format::Json => output::to_json(&compiled),
        Format::Table => output::to_table(&compiled),
    };
    match &args.output {
        Some(path) => {
            write_file(path, text.as_bytes())?;
            eprintln!(
                "wrote {} notes and {} keyframes to {}",
                compiled.timeline.notes.len(),
                compiled.keyframes.len(),
                path.display()
            );
        }
        None => print_stdout(&text)?,
    }
    Ok(ExitCode::SUCCESS)
}
