//! `servoscore play`: the whole pipeline on the rig, then the outputs and the summary.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Result;
use servoscore::perform::{PerformError, PerformOptions, perform};

use crate::args::PlayArgs;
use crate::common::{
    compile_options, interrupt_flag, read_gains_for_rig, read_score, report, rig, score_name,
};

pub fn run(args: PlayArgs) -> Result<ExitCode> {
    let source = read_score(
        &args.file,
        args.common.rig.as_deref(),
        &args.common.midi,
        args.common.transpose.is_some(),
    )?;
    let rig = rig(args.common.rig.as_deref())?;
    let gains = args
        .gains
        .as_deref()
        .map(|path| read_gains_for_rig(path, &rig))
        .transpose()?;
    let options = PerformOptions {
        calibration: args.common.calibration.as_deref(),
        gains,
        compile: compile_options(&args.common),
        seed: args.seed,
        interrupt: Some(interrupt_flag()),
        feedforward: args.feedforward,
    };
    let (performed, stopped) = match perform(&source, &rig, &options) {
        Ok(performed) => (performed, None),
        Err(PerformError::Score(diagnostics)) => {
            report(&source, &diagnostics);
            return Ok(ExitCode::from(1));
        }
        Err(PerformError::Stopped {
            performed,
            cycle,
            time_s,
            reason,
            finger,
        }) => {
            let message = format!(
                "the performance stopped safely at {time_s:.3} s in the score (cycle {cycle}): {reason}; {finger}"
            );
            (*performed, Some(message))
        }
        Err(e) => return Err(anyhow::anyhow!("{e}")),
    };
    report(&source, &performed.diagnostics);
    for adjustment in &performed.trajectory.adjustments {
        eprintln!("note: {}: {adjustment}", source.name());
    }
    let name = score_name(&args.file);
    let dir = args.out.unwrap_or_else(|| Path::new("out").join(&name));
    let title = performed.compiled.timeline.title.clone().unwrap_or(name);
    let written = performed.write_outputs(&dir, &title)?;
    print!("{}", servoscore::judge::report::to_table(&performed.report));
    eprintln!(
        "wrote {}{}",
        written
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        if stopped.is_some() {
            " (up to the stop)"
        } else {
            ""
        }
    );
    if let Some(message) = stopped {
        eprintln!("error: {message}");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
