//! `servoscore check`: every error and warning of each score; writes nothing.

use std::process::ExitCode;

use anyhow::Result;

use crate::args::CheckArgs;
use crate::common::{compile_options, exit_status, instrument, read_score, report};

pub fn run(args: CheckArgs) -> Result<ExitCode> {
    let CheckArgs { files, common } = args;
    let mut instrument = instrument(&common)?;
    let mut failed = false;
    let mut warnings = 0;
    for (i, file) in files.iter().enumerate() {
        let source = read_score(
            file,
            common.rig.as_deref(),
            &common.midi,
            common.transpose.is_some(),
        )?;
        let outcome =
            servoscore_score::compile(&source, &mut *instrument, compile_options(&common));
        report(&source, &outcome.diagnostics);
        warnings += outcome.diagnostics.iter().filter(|d| !d.is_error()).count();
        failed |= outcome.has_errors();
        // Each file starts with a fresh instrument: commands in one score do not leak.
        if i + 1 < files.len() {
            instrument = crate::common::instrument(&common)?;
        }
    }
    if !failed {
        eprintln!(
            "checked {} file{}: no errors{}",
            files.len(),
            if files.len() == 1 { "" } else { "s" },
            if warnings > 0 {
                format!(", {warnings} warning(s)")
            } else {
                String::new()
            }
        );
    }
    Ok(exit_status(failed))
}
