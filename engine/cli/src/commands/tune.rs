//! `servoscore tune`: PID gains from an identified joint model through a tuner plugin.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use servoscore::perform::{PerformError, PerformOptions};
use servoscore::plugins::{self, PluginSource};
use servoscore::studies::compare;

use crate::args::TuneArgs;
use crate::common::{print_gains, read_model, read_source, report, rig, write_file};

/// The `[moves]` table of the pmm tuner's configuration: each joint's largest move in `score`
/// as planned on `rig`.
fn moves_config(score: &Path, rig_path: Option<&Path>) -> Result<String> {
    let source = read_source(score, rig_path)?;
    let rig = rig(rig_path)?;
    match compare::largest_moves(&source, &rig, &PerformOptions::default()) {
        Ok(moves) => Ok(compare::moves_table(&moves)),
        Err(PerformError::Score(diagnostics)) => {
            report(&source, &diagnostics);
            anyhow::bail!("--score {}: the score has errors", score.display());
        }
        Err(e) => anyhow::bail!("--score {}: {e}", score.display()),
    }
}

/// `servoscore tune`: a model file through a tuner plugin → a gains file.
pub fn run(args: TuneArgs) -> Result<ExitCode> {
    let model = read_model(&args.model)?;
    let (plugin, config) = match args.method.as_str() {
        "pmm" => {
            let wm = match args.wm.as_str() {
                "auto" => "\"auto\"".to_string(),
                text => {
                    let wm: f64 = text.parse().map_err(|_| {
                        anyhow::anyhow!("--wm {text}: give a speed in rad/s such as 3, or auto")
                    })?;
                    format!("{wm:?}")
                }
            };
            let mut config = format!(
                "structure = {:?}\nform = {:?}\nwm = {wm}\n",
                args.structure, args.form
            );
            let seconds = args.max_integral_time;
            anyhow::ensure!(
                seconds.is_finite() && seconds >= 0.0,
                "--max-integral-time {seconds}: give the longest integral time in seconds (3 is the default; 0 keeps the matched integral)"
            );
            config.push_str(&format!("max_integral_time_s = {seconds:?}\n"));
            if args.no_prefilter {
                config.push_str("restore_moments = false\n");
            }
            match args.gain_limits.as_str() {
                "none" => {}
                "dynamixel-x" => config.push_str("gain_limits = \"dynamixel-x\"\n"),
                other => anyhow::bail!("--gain-limits {other}: give dynamixel-x or none"),
            }
            if args.feedforward {
                config.push_str("feedforward = true\n");
            }
            if let Some(score) = &args.score {
                config.push_str(&moves_config(score, args.rig.as_deref())?);
            }
            (PluginSource::Builtin("pmm".into()), config)
        }
        "default" => (PluginSource::Builtin("default".into()), String::new()),
        path => (PluginSource::Path(PathBuf::from(path)), String::new()),
    };
    let tuner = plugins::tuner(&plugin, &config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let gains = tuner.compute_gains(&model.model()).map_err(|e| {
        anyhow::anyhow!(
            "the tuner refused the model {}: {}",
            args.model.display(),
            e.0
        )
    })?;
    let info = tuner.describe();
    eprintln!("{}: {}", info.name, info.description);
    print_gains(&gains);
    let text = format!(
        "# servoscore gains from {} by `servoscore tune` ({}: {})\n# controller units of the hardware: see docs/plugins.md\n\n{}",
        args.model.display(),
        info.name,
        info.description,
        servoscore::files::toml_for_people(&gains).context("cannot write the gains as TOML")?
    );
    match &args.output {
        Some(path) => {
            write_file(path, text.as_bytes())?;
            eprintln!("wrote {}", path.display());
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
