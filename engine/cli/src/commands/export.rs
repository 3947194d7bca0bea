//! `servoscore export`: a score's compiled notes as a type-1 MIDI file.

use std::process::ExitCode;

use anyhow::Result;
use servoscore_score::midi;

use crate::args::ExportArgs;
use crate::common::{read_score, report, write_file};

pub fn run(args: ExportArgs) -> Result<ExitCode> {
    let source = read_score(&args.file, None, &args.midi, false)?;
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.file.with_extension("mid"));
    if out == args.file {
        anyhow::bail!(
            "'{}' would be overwritten by its own export; give another name with -o",
            out.display()
        );
    }
    let (exported, diags) = match midi::export(&source) {
        Ok(ok) => ok,
        Err(diags) => {
            report(&source, &diags);
            eprintln!("'{}' has errors; nothing was exported", args.file.display());
            return Ok(ExitCode::from(1));
        }
    };
    report(&source, &diags);
    write_file(&out, &exported.bytes)?;
    eprintln!(
        "exported {} notes to {}{}",
        exported.notes,
        out.display(),
        if exported.slides_restruck > 0 {
            format!(
                " ({} slide(s) wider than ±24 semitones of pitch bend written as new notes)",
                exported.slides_restruck
            )
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}
