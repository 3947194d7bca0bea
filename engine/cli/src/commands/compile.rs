//! `servoscore compile`: a score's notes and keyframes, as JSON or a table.

use std::process::ExitCode;

use anyhow::Result;
use servoscore_score::output;

use crate::args::{CompileArgs, Format};
use crate::common::{
    compile_options, instrument, read_score, report, stream_stdout, write_file_with,
};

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
    // Written as it is made, never whole in memory: a million-note score is hundreds of MB
    // of JSON.
    let write = |out: &mut dyn std::io::Write| match args.format {
        Format::Json => output::write_json(&compiled, out),
        Format::Table => output::write_table(&compiled, out),
    };
    match &args.output {
        Some(path) => {
            write_file_with(path, write)?;
            eprintln!(
                "wrote {} notes and {} keyframes to {}",
                compiled.timeline.notes.len(),
                compiled.keyframes.len(),
                path.display()
            );
        }
        None => stream_stdout(write)?,
    }
    Ok(ExitCode::SUCCESS)
}
