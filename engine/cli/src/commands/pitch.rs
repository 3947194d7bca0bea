//! `servoscore pitch`: a recording's pitch track, printed, and as CSV and SVG on request.

use std::fmt::Write as _;
use std::process::ExitCode;

use anyhow::Result;
use servoscore_plugin_sdk::pitch::{hz_to_midi, note_name};

use crate::args::PitchArgs;
use crate::common::{instrument_of, print_stdout, write_file};

pub fn run(args: PitchArgs) -> Result<ExitCode> {
    let (file, csv, plot) = (&args.file, args.csv.as_deref(), args.plot.as_deref());
    let (samples, rate) = servoscore::judge::audio::read_wav(file)?;
    anyhow::ensure!(
        !samples.is_empty(),
        "'{}' holds no audio samples; record something and try again",
        file.display()
    );
    let rate = f64::from(rate);
    let info = instrument_of(args.rig.as_deref())?.describe();
    let settings =
        servoscore_listen::DetectorSettings::for_instrument(rate, info.min_hz, info.max_hz);
    let track = servoscore_listen::pitch_track(&samples, rate, 0.010, &settings)
        .map_err(|e| anyhow::anyhow!("cannot analyse '{}': {e}", file.display()))?;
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
