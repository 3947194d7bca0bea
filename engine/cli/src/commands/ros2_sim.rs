//! `servoscore ros2-sim`: the simulated arm of a `sim` rig served as a ROS 2 robot
//! (`servoscore_ros2::robot`), until Ctrl-C, SIGTERM or SIGHUP.

use std::process::ExitCode;

use anyhow::Result;

use crate::args::Ros2SimArgs;

#[cfg(not(feature = "ros2"))]
pub fn run(_args: Ros2SimArgs) -> Result<ExitCode> {
    anyhow::bail!(
        "this servoscore was built without ROS 2: build it with `cargo build --release --features ros2` (docs/ros2.md)"
    )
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
    options.domain_id = match args.domain {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v
                .trim()
                .parse()
                .with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a domain id (0–232)"))?,
            _ => 0,
        },
    };
    if options.domain_id > 232 {
        bail!(
            "domain {} is not a ROS 2 domain id: give 0–232",
            options.domain_id
        );
    }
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
