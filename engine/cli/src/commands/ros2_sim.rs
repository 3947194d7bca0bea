//! `servoscore ros2-sim`: the simulated arm of a `sim` rig served as a ROS 2 robot
//! (`servoscore_ros2::robot`), until Ctrl-C, SIGTERM or SIGHUP; and `servoscore ros2-listen`,
//! the listening computer (`servoscore_ros2::listener`).

use std::process::ExitCode;

use anyhow::Result;

use crate::args::{Ros2ListenArgs, Ros2SimArgs};

#[cfg(not(feature = "ros2"))]
const WITHOUT_ROS2: &str = "this servoscore was built without ROS 2: build it with `cargo build --release --features ros2` (docs/ros2.md)";

#[cfg(not(feature = "ros2"))]
pub fn run(_args: Ros2SimArgs) -> Result<ExitCode> {
    anyhow::bail!(WITHOUT_ROS2)
}

#[cfg(not(feature = "ros2"))]
pub fn listen(_args: Ros2ListenArgs) -> Result<ExitCode> {
    anyhow::bail!(WITHOUT_ROS2)
}

/// `--domain`, else `$ROS_DOMAIN_ID`, else 0; checked to be a ROS 2 domain id.
#[cfg(feature = "ros2")]
fn domain_id(given: Option<u16>) -> Result<u16> {
    use anyhow::{Context, bail};
    let id = match given {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v
                .trim()
                .parse()
                .with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a domain id (0–232)"))?,
            _ => 0,
        },
    };
    if id > 232 {
        bail!("domain {id} is not a ROS 2 domain id: give 0–232");
    }
    Ok(id)
}

#[cfg(feature = "ros2")]
pub fn listen(args: Ros2ListenArgs) -> Result<ExitCode> {
    use std::fmt::Write as _;
    use std::io::Write;

    use anyhow::Context;
    use servoscore_ros2::listener::{ListenerOptions, PitchListener};

    use crate::common::{catch_ctrl_c, instrument_of, interrupt_flag};

    if let Some(s) = args.seconds {
        anyhow::ensure!(
            s > 0.0 && s.is_finite(),
            "--seconds must be a positive number of seconds, got {s}"
        );
    }
    let info = instrument_of(args.rig.as_deref())?.describe();
    let options = ListenerOptions {
        domain_id: domain_id(args.domain)?,
        interfaces: if args.loopback {
            vec![std::net::Ipv4Addr::LOCALHOST.into()]
        } else {
            Vec::new()
        },
        namespace: args.namespace,
        audio_topic: args.audio_topic,
        pitch_topic: args.pitch_topic,
        min_hz: info.min_hz,
        max_hz: info.max_hz,
        hop_ms: args.hop_ms,
    };
    if let Err(e) = catch_ctrl_c() {
        eprintln!("warning: Ctrl-C and SIGTERM will not stop ros2-listen cleanly: {e}");
    }
    let mut listener = PitchListener::new(options).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "ros2-listen: listening to {}; Ctrl-C stops",
        listener.describe()
    );
    let _ = std::io::stdout().flush();
    let mut csv = String::from("ros_time_s,hz,confidence\n");
    let stats = listener
        .serve(interrupt_flag(), args.seconds, |e| {
            let _ = writeln!(
                csv,
                "{:.6},{:.4},{:.4}",
                e.header.stamp.nanos() as f64 * 1e-9,
                e.hz,
                e.confidence
            );
        })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "ros2-listen: {} chunks, {:.2} s of sound, {} estimates ({} voiced), {} gap(s) in the stamps{}",
        stats.chunks,
        stats.seconds,
        stats.estimates,
        stats.voiced,
        stats.discontinuities,
        if stats.discontinuities > 0 {
            format!(" (largest {:.1} ms)", stats.largest_jump_ms)
        } else {
            String::new()
        }
    );
    if let Some(path) = &args.out {
        servoscore::files::write_atomic(path, csv.as_bytes())
            .with_context(|| format!("cannot write the track '{}'", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(feature = "ros2")]
pub fn run(args: Ros2SimArgs) -> Result<ExitCode> {
    use std::io::Write;

    use anyhow::{Context, bail};
    use servoscore::plugins::PluginSource;
    use servoscore::rig::BUILTIN_RIG_TOML;
    use servoscore_dynamixel_emulator::world_of_rig_in;
    use servoscore_ros2::robot::{RobotOptions, SimRobot};

    use crate::common::{catch_ctrl_c, interrupt_flag, rig, toml_error};

    let (text, origin, dir) = match &args.rig {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str::<toml::Table>(&text).map_err(|e| toml_error("rig", path, &text, &e))?;
            let loaded = rig(Some(path))?;
            match loaded.hardware.as_ref().map(|h| &h.source) {
                Some(PluginSource::Builtin(name)) if name == "sim" => {}
                other => bail!(
                    "{}: its hardware is {other:?}, not the simulator: give a `sim` rig (for example rigs/sim.toml) as the world to serve",
                    path.display()
                ),
            }
            (
                text,
                path.display().to_string(),
                path.parent().map(|p| p.to_path_buf()),
            )
        }
        None => (
            BUILTIN_RIG_TOML.to_string(),
            "the built-in rig".to_string(),
            None,
        ),
    };
    let mut sim =
        world_of_rig_in(&text, &origin, dir.as_deref()).map_err(|e| anyhow::anyhow!(e))?;
    if let Some(seed) = args.seed {
        sim.seed = seed;
    }
    let mut options = RobotOptions::new(sim);
    options.controller = args.controller;
    options.namespace = args.namespace;
    options.lock_step = args.lock_step;
    options.clock = args.clock;
    options.inactive = args.inactive;
    if let Some(s) = args.deactivate_after {
        if !(s.is_finite() && s >= 0.0) {
            anyhow::bail!("--deactivate-after {s}: give a time in seconds, 0 or more");
        }
        if args.lock_step {
            anyhow::bail!("--deactivate-after runs on the wall clock: leave out --lock-step");
        }
        options.deactivate_after_s = Some(s);
    }
    options.domain_id = domain_id(args.domain)?;
    if args.loopback {
        options.interfaces = vec![std::net::Ipv4Addr::LOCALHOST.into()];
    }
    if let Err(e) = catch_ctrl_c() {
        eprintln!("warning: Ctrl-C and SIGTERM will not stop ros2-sim cleanly: {e}");
    }
    let mut robot = SimRobot::new(options).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("ros2-sim: serving {}; Ctrl-C stops", robot.describe());
    let _ = std::io::stdout().flush();
    let stats = robot
        .serve(interrupt_flag(), |event| eprintln!("warning: {event}"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "ros2-sim: stopped after {} updates; {} trajectories followed, {} refused, {} updates late",
        stats.updates, stats.trajectories, stats.refused, stats.late
    );
    Ok(ExitCode::SUCCESS)
}
