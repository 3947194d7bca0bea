//! `servoscore listen`: a live tuner on an input device (servoscore_capture::tuner).

use std::io::{IsTerminal, Write};
use std::process::ExitCode;

use anyhow::{Context, Result};
use servoscore_capture::tuner::{ListenOptions, listen};
use servoscore_capture::{CaptureConfig, DeviceSpec};

use crate::args::ListenArgs;
use crate::common::{catch_ctrl_c, instrument_of, interrupted};

/// The detector's rate: the engine's audio rate, whatever the device gives.
const DETECTOR_RATE: u32 = 44_100;

pub fn run(args: ListenArgs) -> Result<ExitCode> {
    if let Some(s) = args.seconds {
        anyhow::ensure!(
            s > 0.0 && s.is_finite(),
            "--seconds must be a positive number of seconds, got {s}"
        );
    }
    let info = instrument_of(args.rig.as_deref())?.describe();
    let device: DeviceSpec = args.device.parse().unwrap_or_default();
    let config = CaptureConfig {
        device,
        channel: args.channel,
        sample_rate: args.sample_rate,
        output_rate: Some(DETECTOR_RATE),
        latency_ms: args.latency_ms,
        ..CaptureConfig::default()
    };
    let mut capture = servoscore_capture::open(&config)?;
    if let Err(e) = catch_ctrl_c() {
        log::warn!("Ctrl-C will not stop listening cleanly: {e}");
    }
    let format = capture.format().clone();
    eprintln!(
        "listening to '{}' ({} Hz, {} ch, {}{}), detector at {} Hz for {:.0}–{:.0} Hz; Ctrl-C stops",
        capture.device(),
        format.sample_rate,
        format.channels,
        format.sample_format,
        args.channel
            .map_or(", mixed".to_string(), |c| format!(", channel {c}")),
        capture.rate(),
        info.min_hz,
        info.max_hz
    );
    let settings = servoscore_listen::DetectorSettings::for_instrument(
        f64::from(capture.rate()),
        info.min_hz,
        info.max_hz,
    );
    let options = ListenOptions {
        seconds: args.seconds,
        keep_audio: args.record.is_some(),
        ..ListenOptions::default()
    };
    let terminal = std::io::stdout().is_terminal();
    let mut stdout = std::io::stdout().lock();
    let heard = listen(&mut capture, settings, &options, interrupted, |reading| {
        // A reader that went away (`| head`) only ends the display.
        let _ = if terminal {
            write!(stdout, "\r{}", reading.line()).and_then(|_| stdout.flush())
        } else {
            writeln!(stdout, "{}", reading.line())
        };
    });
    if terminal {
        let _ = writeln!(stdout);
    }
    drop(stdout);
    let heard = heard?;
    drop(capture);
    if heard.overruns > 0 {
        eprintln!(
            "warning: {} samples were dropped because the tuner fell behind",
            heard.overruns
        );
    }
    eprintln!("heard {:.2} s", heard.seconds);
    if let Some(path) = &args.record {
        servoscore::judge::audio::write_wav(path, &heard.audio, heard.rate)
            .with_context(|| format!("cannot write the recording '{}'", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
