//! `servoscore devices`: the audio input devices, with their rates and channels.

use std::fmt::Write as _;
use std::process::ExitCode;

use anyhow::Result;

use crate::common::print_stdout;

pub fn run() -> Result<ExitCode> {
    let devices = servoscore_capture::input_devices()?;
    let mut out = String::new();
    if devices.is_empty() {
        eprintln!(
            "no audio input devices: connect a microphone, or start PulseAudio/PipeWire (see docs/microphone.md)"
        );
        return Ok(ExitCode::from(1));
    }
    for d in &devices {
        let default = d.default_config.as_ref().map_or(String::new(), |c| {
            format!(
                "  default {} Hz, {} ch, {}",
                c.sample_rate, c.channels, c.sample_format
            )
        });
        let _ = writeln!(
            out,
            "{:>2}{} {} [{}]{default}",
            d.index,
            if d.is_default { "*" } else { " " },
            d.name,
            d.id
        );
        let rates: Vec<String> = d.sample_rates.iter().map(u32::to_string).collect();
        let channels: Vec<String> = d.channels.iter().map(u16::to_string).collect();
        let _ = writeln!(
            out,
            "      rates (Hz): {}\n      channels: {}",
            if rates.is_empty() {
                "?".into()
            } else {
                rates.join(", ")
            },
            if channels.is_empty() {
                "?".into()
            } else {
                channels.join(", ")
            }
        );
    }
    out.push_str("(* = the default input; open one with `servoscore listen --device N`)\n");
    print_stdout(&out)?;
    Ok(ExitCode::SUCCESS)
}
