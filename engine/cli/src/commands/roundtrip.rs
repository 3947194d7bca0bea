//! `servoscore roundtrip`: an audio path's round trip, clicks played and heard
//! (servoscore_capture::roundtrip).

use std::process::ExitCode;

use anyhow::{Result, bail};
use servoscore_capture::roundtrip::{RoundTripConfig, measure, measure_external};
use servoscore_capture::{CaptureConfig, PlaybackConfig};

use crate::args::RoundtripArgs;
use crate::common::rig;

pub fn run(args: RoundtripArgs) -> Result<ExitCode> {
    if args.clicks == 0 {
        bail!("--clicks must be at least 1");
    }
    let input = match &args.rig {
        Some(path) => {
            let rig = rig(Some(path))?;
            match rig.audio {
                Some(audio) => audio.capture,
                None => bail!(
                    "{}: the rig has no [audio] table to listen through (docs/microphone.md)",
                    path.display()
                ),
            }
        }
        None => CaptureConfig {
            device: args.device.as_deref().unwrap_or("default").parse()?,
            channel: args.channel,
            sample_rate: args.sample_rate,
            ..CaptureConfig::default()
        },
    };
    let applied_ms = input.latency_ms;
    let config = RoundTripConfig {
        input,
        output: PlaybackConfig {
            device: args.output.parse()?,
            ..PlaybackConfig::default()
        },
        clicks: args.clicks,
        ..RoundTripConfig::default()
    };
    let rt = match &args.emulator {
        None => {
            eprintln!(
                "clicking {} times through output '{}', listening on '{}'…",
                config.clicks, config.output.device, config.input.device
            );
            measure(&config)?
        }
        Some(path) => {
            let path = path
                .clone()
                .unwrap_or_else(servoscore_dynamixel::config::bus_file_path);
            let bus = servoscore_dynamixel::BusFile::read_running(&path)
                .map_err(|e| anyhow::anyhow!(e))?;
            let socket = std::path::PathBuf::from(&bus.control_socket);
            eprintln!(
                "the emulator of {} clicks {} times in its sound out, listening on '{}'…",
                path.display(),
                config.clicks,
                config.input.device
            );
            measure_external(&config, "the emulator's sound out", || {
                let answer = servoscore_dynamixel_emulator::send_command(&socket, "click")
                    .map_err(|e| format!("{}: {e}", socket.display()))?;
                let ns: i64 = answer
                    .split("at_ns=")
                    .nth(1)
                    .and_then(|v| v.trim().parse().ok())
                    .ok_or_else(|| format!("the emulator answered {answer:?}"))?;
                Ok(servoscore_capture::clock::instant_of_monotonic_ns(ns))
            })?
        }
    };
    for (k, ms) in rt.clicks_ms.iter().enumerate() {
        match ms {
            Some(ms) => println!("click {:>2}: {ms:8.2} ms", k + 1),
            None => println!("click {:>2}: not heard", k + 1),
        }
    }
    println!(
        "round trip: median {:.2} ms, spread {:.2} ms over {} of {} clicks{}",
        rt.median_ms,
        rt.spread_ms,
        rt.clicks_ms.iter().flatten().count(),
        config.clicks,
        if applied_ms != 0.0 {
            format!(" (after the rig's latency_ms = {applied_ms})")
        } else {
            String::new()
        }
    );
    if let Some(ms) = rt.output_reported_ms {
        println!("the output driver reports {ms:.2} ms of its own delay (not always reliable)");
    }
    if rt.overruns > 0 || rt.underruns > 0 {
        println!(
            "warning: {} input samples dropped, {} output samples missed: the machine was too busy, measure again",
            rt.overruns, rt.underruns
        );
    }
    println!(
        "for sound made as these clicks were: [audio] latency_ms = {:.1}",
        applied_ms + rt.median_ms
    );
    Ok(ExitCode::SUCCESS)
}
