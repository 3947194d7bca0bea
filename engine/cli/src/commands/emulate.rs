//! `servoscore emulate`: a Dynamixel bus emulator on a pseudo-terminal, with the servos of a
//! `dynamixel` rig and the simulator's arm as their motors (`servoscore-dynamixel-emulator`).
//!
//! It prints the pty's path and writes the bus file that `port = "emulator"` reads, then runs
//! until Ctrl-C, SIGTERM or SIGHUP (ctrlc's `termination` feature: a plain `kill`, a closed
//! terminal) or a `quit` command, taking commands (`status`, `fault …`, `clear ID`) on standard
//! input and on its control socket; each way out removes the bus file and the sockets.

use std::io::BufRead;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use servoscore::plugins::PluginSource;
use servoscore::rig::BUILTIN_RIG_TOML;
use servoscore_dynamixel_emulator::{Emulator, FaultSpec, world_of_rig_in};

use crate::args::EmulateArgs;
use crate::common::{catch_ctrl_c, interrupted, rig, toml_error};

pub fn run(args: EmulateArgs) -> Result<ExitCode> {
    let Some(rig_path) = args.rig else {
        bail!(
            "give the rig whose servos to emulate: servoscore emulate --rig rigs/sciurus17-dynamixel.toml"
        );
    };
    let rig = rig(Some(&rig_path))?;
    let Some(hardware) = &rig.hardware else {
        bail!("{}: the rig has no [hardware] table", rig_path.display());
    };
    if hardware.source != PluginSource::Builtin("dynamixel".into()) {
        bail!(
            "{}: the rig's hardware is {:?}, not the dynamixel plugin: nothing to emulate",
            rig_path.display(),
            hardware.source
        );
    }
    let bus_file = args
        .bus_file
        .unwrap_or_else(servoscore_dynamixel::config::bus_file_path);
    let rig_dir = rig_path.parent().unwrap_or(std::path::Path::new("."));
    let mut options = servoscore_dynamixel_emulator::options_for_rig(
        &hardware.config_toml,
        rig_dir,
        BUILTIN_RIG_TOML,
        bus_file,
    )
    .map_err(|e| anyhow::anyhow!("{}: {e}", rig_path.display()))?;
    if let Some(world) = &args.world {
        let text = std::fs::read_to_string(world)
            .with_context(|| format!("cannot read {}", world.display()))?;
        // A syntax error is shown at its line and column, as in any other rig file.
        toml::from_str::<toml::Table>(&text)
            .map_err(|e| toml_error("world rig", world, &text, &e))?;
        options.world = world_of_rig_in(&text, &world.display().to_string(), world.parent())
            .map_err(|e| anyhow::anyhow!(e))?;
    } else {
        // The emulated servos drive the arm of the rig they belong to.
        options.world.robot = Some(rig.robot.clone());
    }
    if let Some(seed) = args.seed {
        options.world.seed = seed;
    }
    options.lock_step = args.lock_step;
    for spec in &args.fault {
        options
            .faults
            .push(FaultSpec::parse(spec).map_err(|e| anyhow::anyhow!("--fault {e}"))?);
    }
    let ids: Vec<String> = options.joints.iter().map(|j| j.id.to_string()).collect();
    let (options_rate, baud) = (options.host_rate_hz, options.baud);
    let emulator = Emulator::start(options).map_err(|e| anyhow::anyhow!("{e}"))?;
    // Kept until the end: dropping it stops the sound.
    let _playback = match &args.sound_out {
        Some(device) => Some(sound_out(&emulator, device)?),
        None => None,
    };
    if let Err(e) = catch_ctrl_c() {
        eprintln!(
            "warning: Ctrl-C, SIGTERM and SIGHUP will not stop the emulator cleanly (its bus file would be left behind): {e}"
        );
    }
    println!(
        "emulating {} servo(s) (ids {}) of rig '{}' on {}",
        ids.len(),
        ids.join(", "),
        rig.name,
        emulator.port().display()
    );
    if args.lock_step {
        println!(
            "lock-step: {} ms of simulated time per control cycle (rate_hz {}); wire time at {} baud counted, not waited",
            1000.0 / options_rate,
            options_rate,
            baud
        );
    } else {
        println!("wall clock: real time, answers delayed by their wire time at {baud} baud");
    }
    println!("bus file: {}", emulator.bus_file().display());
    println!("audio socket: {}", emulator.audio_socket().display());
    if let Some(playback) = &_playback {
        let f = playback.format();
        println!(
            "sound out: '{}' ({} Hz, {} ch)",
            playback.device(),
            f.sample_rate,
            f.channels
        );
    }
    println!("control socket: {}", emulator.control_socket().display());
    println!(
        "commands: status | fault ID KIND [key=value …] | clear ID | {}quit; Ctrl-C stops",
        if _playback.is_some() { "click | " } else { "" }
    );

    // Commands typed on standard input (a closed input just ends this thread).
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut last_status = Instant::now();
    while !interrupted() && !emulator.stopping() {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(line) if line.trim().is_empty() => {}
            Ok(line) => match emulator.command(&line) {
                Ok(answer) => println!("{answer}"),
                Err(e) => println!("error: {e}"),
            },
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            // Standard input is closed (a service, a test): only the socket takes commands.
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        if let Some(every) = args.status_every
            && last_status.elapsed().as_secs_f64() >= every
        {
            println!("{}", emulator.status());
            if let Some(playback) = &_playback {
                println!("{}", sound_out_line(playback));
            }
            last_status = Instant::now();
        }
    }
    println!("{}", emulator.status());
    if let Some(playback) = &_playback {
        println!("{}", sound_out_line(playback));
    }
    emulator.stop();
    Ok(ExitCode::SUCCESS)
}

/// What the sound out did: a line for people and tests.
fn sound_out_line(playback: &servoscore_capture::Playback) -> String {
    let s = playback.stats();
    let error = playback
        .error()
        .map_or(String::new(), |e| format!(" error: {e}"));
    format!(
        "sound out: played={} underruns={} dropped={} skipped={} stretched={}{error}",
        s.played, s.underruns, s.dropped, s.skipped, s.stretched
    )
}

/// Opens `device` and has the emulator play its otamatone into it.
fn sound_out(emulator: &Emulator, device: &str) -> Result<servoscore_capture::Playback> {
    let config = servoscore_capture::PlaybackConfig {
        device: device.parse().unwrap_or_default(),
        input_rate: servoscore_dynamixel_emulator::SOUND_RATE_HZ as u32,
        ..servoscore_capture::PlaybackConfig::default()
    };
    let (playback, mut feed) = servoscore_capture::open_output(&config).context("--sound-out")?;
    emulator
        .play_sound_into(Box::new(move |samples| feed.push(samples)))
        .map_err(|e| anyhow::anyhow!("--sound-out: {e}"))?;
    Ok(playback)
}
