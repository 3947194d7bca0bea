//! `servoscore emulate`: a Dynamixel bus emulator on a pseudo-terminal, with the servos of a
//! `dynamixel` rig and the simulator's arm as their motors (`servoscore-dynamixel-emulator`).
//!
//! It prints the pty's path and writes the bus file that `port = "emulator"` reads, then runs
//! until Ctrl-C or a `quit` command, taking commands (`status`, `fault …`, `clear ID`) on
//! standard input and on its control socket.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use servoscore::plugins::PluginSource;
use servoscore::rig::{BUILTIN_RIG_TOML, Rig};
use servoscore_dynamixel_emulator::{Emulator, FaultSpec, world_of_rig};

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore emulate --rig rigs/sciurus17-dynamixel.toml\n  servoscore play scores/mary.score --rig rigs/sciurus17-dynamixel.toml   (in another terminal)\n  servoscore emulate --rig rigs/sciurus17-dynamixel.toml --fault \"12 overload after_s=3\"\n  servoscore emulate --rig my-rig.toml --bus-file /tmp/bus.toml --status-every 1\n  SERVOSCORE_EMULATOR=/tmp/bus.toml servoscore play song.score --rig my-rig.toml\n\nServes the rig's servos ([[hardware.config.joints]]: id, model) on a pseudo-terminal, their\nmotors the simulated arm of [hardware.config.emulator] world (default: the built-in simulated\nrig), its otamatone's sound on the audio socket. A rig with port = \"emulator\" finds it through\nthe bus file (default: $SERVOSCORE_EMULATOR, else $XDG_RUNTIME_DIR/servoscore-emulator.toml).\nCommands on standard input or the control socket: status | fault ID KIND [after_s=S]\n[count=N] [every=N] [delay_ms=MS] | clear ID | quit. KIND: silent, crc, slow, overload,\noverheat, voltage, electrical-shock, encoder. See docs/hardware.md."
)]
pub struct EmulateArgs {
    /// The rig whose servos to emulate (its hardware plugin must be `dynamixel`).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// Where to write the bus file (the sockets go beside it).
    #[arg(long, value_name = "FILE")]
    pub bus_file: Option<PathBuf>,
    /// The simulated world: a `sim` rig whose [hardware.config] to use (overrides the rig's).
    #[arg(long, value_name = "RIG")]
    pub world: Option<PathBuf>,
    /// The simulator's noise seed (overrides the world's).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// A fault to inject, as `ID KIND [key=value …]` (repeatable); armed when the servo's
    /// torque is first turned on.
    #[arg(long, value_name = "SPEC")]
    pub fault: Vec<String>,
    /// Print the status line (finger, torque, errors) every this many seconds.
    #[arg(long, value_name = "S")]
    pub status_every: Option<f64>,
}

static STOP: AtomicBool = AtomicBool::new(false);

pub fn emulate(args: EmulateArgs) -> Result<ExitCode> {
    let Some(rig_path) = args.rig else {
        bail!(
            "give the rig whose servos to emulate: servoscore emulate --rig rigs/sciurus17-dynamixel.toml"
        );
    };
    let rig = Rig::load(&rig_path).map_err(|e| anyhow::anyhow!("{e}"))?;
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
        options.world =
            world_of_rig(&text, &world.display().to_string()).map_err(|e| anyhow::anyhow!(e))?;
    }
    if let Some(seed) = args.seed {
        options.world.seed = seed;
    }
    for spec in &args.fault {
        options
            .faults
            .push(FaultSpec::parse(spec).map_err(|e| anyhow::anyhow!("--fault {e}"))?);
    }
    let ids: Vec<String> = options.joints.iter().map(|j| j.id.to_string()).collect();
    let emulator = Emulator::start(options).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Err(e) = ctrlc::set_handler(|| STOP.store(true, Ordering::Relaxed)) {
        eprintln!("warning: Ctrl-C will not stop the emulator cleanly: {e}");
    }
    println!(
        "emulating {} servo(s) (ids {}) of rig '{}' on {}",
        ids.len(),
        ids.join(", "),
        rig.name,
        emulator.port().display()
    );
    println!("bus file: {}", emulator.bus_file().display());
    println!("audio socket: {}", emulator.audio_socket().display());
    println!("control socket: {}", emulator.control_socket().display());
    println!("commands: status | fault ID KIND [key=value …] | clear ID | quit; Ctrl-C stops");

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
    while !STOP.load(Ordering::Relaxed) && !emulator.stopping() {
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
            last_status = Instant::now();
        }
    }
    println!("{}", emulator.status());
    emulator.stop();
    Ok(ExitCode::SUCCESS)
}
