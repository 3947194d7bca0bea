//! `servoscore calibrate`: the scale search on the rig, with a progress bar, then the
//! calibration file.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use servoscore::studies::calibrate;

use crate::args::CalibrateArgs;
use crate::common::{interrupt_flag, read_gains_for_rig, rig, write_file_as};

/// A note name for `--notes` / `--range`, as a MIDI number.
fn note_arg(flag: &str, name: &str) -> Result<i32> {
    servoscore_plugin_sdk::pitch::parse_note_name(name).ok_or_else(|| {
        anyhow::anyhow!(
            "{flag}: '{name}' is not a note; write a letter a–g, optional # or b, and an octave, e.g. c4, f#3, bb4"
        )
    })
}

/// The targets `--notes` or `--range` ask for (empty: the instrument's range).
fn targets(notes: Option<&str>, range: Option<&str>) -> Result<Vec<calibrate::Target>> {
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    if let Some(notes) = notes {
        let mut targets = Vec::new();
        for name in notes.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let midi = note_arg("--notes", name)?;
            if !targets
                .iter()
                .any(|t: &calibrate::Target| t.name == calibrate::Target::note(midi, a4).name)
            {
                targets.push(calibrate::Target::note(midi, a4));
            }
        }
        anyhow::ensure!(
            !targets.is_empty(),
            "--notes: name at least one note, e.g. c4,d4,e4,g4"
        );
        return Ok(targets);
    }
    if let Some(range) = range {
        let (low, high) = range.split_once("..").ok_or_else(|| {
            anyhow::anyhow!("--range: '{range}' is not a range; write LOW..HIGH, e.g. c4..c6")
        })?;
        let (low, high) = (note_arg("--range", low)?, note_arg("--range", high)?);
        return Ok(calibrate::chromatic(low, high, a4));
    }
    Ok(Vec::new())
}

/// `servoscore calibrate`: the scale search, with a progress bar, then the file.
pub fn run(args: CalibrateArgs) -> Result<ExitCode> {
    let rig = rig(args.rig.as_deref())?;
    let targets = targets(args.notes.as_deref(), args.range.as_deref())?;
    let gains = args
        .gains
        .as_deref()
        .map(|path| read_gains_for_rig(path, &rig))
        .transpose()?;
    let output = args
        .output
        .unwrap_or_else(|| PathBuf::from(format!("{}-calibration.toml", rig.name)));
    let options = calibrate::CalibrateOptions {
        targets,
        calibration: args.calibration.as_deref(),
        gains,
        seed: args.seed,
        search: calibrate::SearchSettings::default(),
        interrupt: Some(interrupt_flag()),
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>9} [{bar:32}] {pos}/{len} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    // Each result is a line above the bar; without a terminal (the bar hidden) a plain line.
    let say = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    let mut on_event = |event: calibrate::Event<'_>| match event {
        calibrate::Event::Searching { total } => {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_prefix("searching");
            say(format!("searching {total} pitch(es) on rig '{}'", rig.name));
        }
        calibrate::Event::Searched { outcome, .. } => {
            bar.inc(1);
            match outcome {
                Ok(f) => {
                    bar.set_message(f.target.name.clone());
                    say(format!(
                        "  {:<4} {:>8.2} Hz  found at {:>7.2} mm  {:>+5.1} cents  spread {:.2}  {} step(s)  {:.1} s",
                        f.target.name,
                        f.target.hz,
                        f.position_mm,
                        f.cents_error,
                        f.spread_cents,
                        f.steps,
                        f.search_s
                    ));
                }
                Err(m) => {
                    bar.set_message(m.target.name.clone());
                    say(format!("  {:<4} not found: {}", m.target.name, m.reason));
                }
            }
        }
        calibrate::Event::Checking { total } => {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_prefix("checking");
            say(format!("checking the fitted map at {total} pitch(es)"));
        }
        calibrate::Event::Checked { checked, .. } => {
            bar.inc(1);
            bar.set_message(checked.target.name.clone());
            say(match checked.residual_cents {
                Some(r) => format!(
                    "  {:<4} at {:>7.2} mm  {:>+5.1} cents{}",
                    checked.target.name,
                    checked.position_mm,
                    r,
                    if r.abs() > options.search.tolerance_cents {
                        "  (outside the tolerance)"
                    } else {
                        ""
                    }
                ),
                None => format!(
                    "  {:<4} at {:>7.2} mm  no sound",
                    checked.target.name, checked.position_mm
                ),
            });
        }
    };
    let result = calibrate::calibrate(&rig, &options, &mut on_event);
    bar.finish_and_clear();
    let run = match result {
        Ok(run) => run,
        Err(e) => {
            if output.exists() {
                eprintln!("{} was left as it was", output.display());
            }
            return Err(anyhow::anyhow!("{e}"));
        }
    };
    write_file_as(
        "calibration",
        &output,
        run.calibration.to_toml_string().as_bytes(),
    )?;
    let tolerance = options.search.tolerance_cents;
    let outside = run
        .checked
        .iter()
        .filter(|c| c.residual_cents.is_none_or(|r| r.abs() > tolerance))
        .count();
    println!(
        "wrote {}: {} point(s), {} not found, check {}",
        output.display(),
        run.found.len(),
        run.missed.len(),
        match run.worst_residual_cents() {
            Some(worst) if outside == 0 => format!("within ±{tolerance} cents (worst {worst:.1})"),
            _ => format!("{outside} point(s) outside ±{tolerance} cents"),
        }
    );
    for m in &run.missed {
        println!("  not found: {m}");
    }
    println!(
        "play with it: servoscore play SCORE --calibration {}{}",
        output.display(),
        args.rig
            .as_deref()
            .map(|r| format!(" --rig {}", r.display()))
            .unwrap_or_default()
    );
    Ok(ExitCode::SUCCESS)
}
