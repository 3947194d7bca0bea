//! `servoscore pitch`: a recording's pitch track, printed, and as CSV and SVG on request.

use std::fmt::Write as _;
use std::process::ExitCode;

use anyhow::Result;
use servoscore_plugin_sdk::pitch::{hz_to_midi, note_name};

use crate::args::{MidiArgs, PitchArgs};
use crate::common::{instrument_of, print_stdout, read_score, report, write_file};
use servoscore::judge::report::{ExpectedNote, PITCH_HOP_S, informed_recording};

pub fn run(args: PitchArgs) -> Result<ExitCode> {
    let (file, csv, plot) = (&args.file, args.csv.as_deref(), args.plot.as_deref());
    let (samples, rate) = servoscore::judge::audio::read_wav(file)?;
    anyhow::ensure!(
        !samples.is_empty(),
        "'{}' holds no audio samples; record something and try again",
        file.display()
    );
    let rate = f64::from(rate);
    let (min_hz, max_hz) = match &args.instrument {
        None => {
            let info = instrument_of(args.rig.as_deref())?.describe();
            (info.min_hz, info.max_hz)
        }
        Some(name) => servoscore_listen::instrument_family(name).ok_or_else(|| {
            anyhow::anyhow!(
                "--instrument {name}: no such instrument family; the families are {} (or give --min-hz and --max-hz)",
                servoscore_listen::INSTRUMENT_FAMILIES
                    .iter()
                    .map(|(n, ..)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?,
    };
    let mut settings = match (args.min_hz, args.max_hz) {
        (None, None) => servoscore_listen::DetectorSettings::for_instrument(rate, min_hz, max_hz),
        (low, high) => {
            let low = low.unwrap_or(min_hz);
            let high = high.unwrap_or(max_hz);
            anyhow::ensure!(
                low.is_finite() && high.is_finite() && 0.0 < low && low < high && high < rate / 4.0,
                "--min-hz {low} and --max-hz {high} do not make a range to listen over: give 0 < min < max < {} Hz (a quarter of the recording's rate)",
                rate / 4.0
            );
            servoscore_listen::DetectorSettings::for_range(rate, low, high)
        }
    };
    // A recording made in a room: its DC, its mains hum and its level put right first, and the
    // silence gate set above what is left of the room.
    let conditioned =
        (!args.raw).then(|| servoscore_listen::front_end::condition_recording(&samples, rate));
    if let Some(c) = &conditioned {
        eprintln!("{}: {}", file.display(), c.findings.summary());
        if let Some(warning) = c.findings.clipping_warning() {
            eprintln!("warning: {}: {warning}", file.display());
        }
        settings.min_rms = c.findings.min_rms(settings.min_rms);
    }
    let heard = conditioned
        .as_ref()
        .map_or(&samples[..], |c| &c.samples[..]);
    let track = servoscore_listen::pitch_track(heard, rate, PITCH_HOP_S, &settings)
        .map_err(|e| anyhow::anyhow!("cannot analyse '{}': {e}", file.display()))?;
    let track = match &args.score {
        None => track,
        Some(score) => {
            let notes = expected_notes(score)?;
            let (informed, held) =
                informed_recording(&track, heard, rate, &settings, &notes, args.score_at);
            eprintln!("{}", judged(score, &notes, &held));
            informed
        }
    };
    if let Some(path) = &args.onsets {
        let pitches: Vec<(f64, f64)> = track.iter().map(|e| (e.time_s, e.hz)).collect();
        let flux = servoscore_listen::onset::onsets(heard, rate);
        let onsets = servoscore_listen::onset::note_changes(
            &flux,
            &pitches,
            servoscore::judge::report::LEGATO_CHANGE_CENTS,
            servoscore_listen::onset::NOTE_CHANGE_HOLD_S,
        );
        let mut csv = String::from("onset_s\n");
        for t in &onsets {
            let _ = writeln!(csv, "{t:.4}");
        }
        write_file(path, csv.as_bytes())?;
        eprintln!(
            "{}: {} onsets ({} attacks, {} slurred changes) in {}",
            file.display(),
            onsets.len(),
            flux.len(),
            onsets.len() - flux.len(),
            path.display()
        );
    }
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    let mut table = String::from("time_s,hz,note,cents,confidence\n");
    for e in &track {
        if e.hz > 0.0 {
            let midi = hz_to_midi(e.hz, a4);
            let _ = writeln!(
                table,
                "{:.4},{:.3},{},{:+.1},{:.3}",
                e.time_s,
                e.hz,
                note_name(midi.round()),
                (midi - midi.round()) * 100.0,
                e.confidence
            );
        } else {
            let _ = writeln!(table, "{:.4},0,,,{:.3}", e.time_s, e.confidence);
        }
    }
    if let Some(path) = csv {
        write_file(path, table.as_bytes())?;
    }
    if let Some(path) = plot {
        let times: Vec<f64> = track.iter().map(|e| e.time_s).collect();
        let hz: Vec<f64> = track.iter().map(|e| e.hz).collect();
        let title = format!("pitch of {}", file.display());
        servoscore::judge::plots::pitch_svg(path, &title, &times, &hz, &[])?;
    }
    print_stdout(&table.replace(',', "\t"))?;
    let voiced: Vec<f64> = track.iter().filter(|e| e.hz > 0.0).map(|e| e.hz).collect();
    eprintln!(
        "{}: {:.2} s at {} Hz, {} estimates, {:.0} % voiced{}",
        file.display(),
        samples.len() as f64 / rate,
        rate,
        track.len(),
        100.0 * voiced.len() as f64 / track.len().max(1) as f64,
        if voiced.is_empty() {
            String::new()
        } else {
            let mut sorted = voiced.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            format!(
                ", median {median:.2} Hz ({})",
                note_name(hz_to_midi(median, a4))
            )
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// The notes of the score at `path` (any format `check` reads), as a recording should hold
/// them: each for its written length.
fn expected_notes(path: &std::path::Path) -> Result<Vec<ExpectedNote>> {
    // No instrument range check: the recording may be of any instrument.
    let source = read_score(path, None, &MidiArgs::default(), true)?;
    let (timeline, diagnostics) = servoscore_score::notes(&source);
    report(&source, &diagnostics);
    anyhow::ensure!(
        !servoscore_score::diagnostic::has_errors(&diagnostics),
        "--score {}: the score has errors (above); fix them and listen again",
        path.display()
    );
    anyhow::ensure!(
        !timeline.notes.is_empty(),
        "--score {}: the score plays no notes",
        path.display()
    );
    Ok(timeline
        .notes
        .iter()
        .map(|n| ExpectedNote {
            start_s: n.start_s,
            end_s: n.start_s + n.duration_s,
            hz: n.hz,
        })
        .collect())
}

/// Each note's held pitch against the score, in a few lines: how many were in tune, and the
/// ones that were not (at most ten named).
fn judged(score: &std::path::Path, notes: &[ExpectedNote], held: &[Option<f64>]) -> String {
    const SHOWN: usize = 10;
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    let name = |hz: f64| note_name(hz_to_midi(hz, a4).round());
    let mut in_tune = 0;
    let mut off = Vec::new();
    for (i, (note, heard)) in notes.iter().zip(held).enumerate() {
        let line = match heard {
            Some(hz) => {
                let c = servoscore_plugin_sdk::pitch::cents(*hz, note.hz);
                if c.abs() < 50.0 {
                    in_tune += 1;
                    continue;
                }
                format!("heard {} ({c:+.0} cents)", name(*hz))
            }
            None => "not heard".to_string(),
        };
        off.push(format!(
            "  note {} {} at {:.2} s: {line}",
            i + 1,
            name(note.hz),
            note.start_s
        ));
    }
    let mut text = format!(
        "{}: {} notes, {in_tune} heard within 50 cents of the score, {} not",
        score.display(),
        notes.len(),
        off.len()
    );
    for line in off.iter().take(SHOWN) {
        text.push('\n');
        text.push_str(line);
    }
    if off.len() > SHOWN {
        let _ = write!(text, "\n  … and {} more", off.len() - SHOWN);
    }
    text
}
