//! `servoscore identify`: excite, fit, report, plot, write the model file.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::args::IdentifyArgs;
use crate::common::{interrupt_flag, read_gains_for_rig, rig, write_file_as};

pub fn run(args: IdentifyArgs) -> Result<ExitCode> {
    use servoscore::studies::identify::{IdentifyOptions, identify};
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds >= 2.0,
        "--seconds {}: excite each joint for at least 2 s (30 s is the default)",
        args.seconds
    );
    anyhow::ensure!(
        args.amplitude.is_finite() && args.amplitude > 0.0 && args.amplitude <= 0.5,
        "--amplitude {}: give a fraction of the effort limit above 0 and at most 0.5 (0.08 is the default)",
        args.amplitude
    );
    let rig = rig(args.rig.as_deref())?;
    let gains = args
        .gains
        .as_deref()
        .map(|path| read_gains_for_rig(path, &rig))
        .transpose()?;
    let output = args
        .output
        .unwrap_or_else(|| PathBuf::from(format!("{}-model.toml", rig.name)));
    let plots = args
        .plots
        .unwrap_or_else(|| Path::new("out").join("identify"));
    let options = IdentifyOptions {
        joints: args.joints,
        gains,
        seed: args.seed,
        seconds: args.seconds,
        amplitude_fraction: args.amplitude,
        open_loop: args.open_loop,
        interrupt: Some(interrupt_flag()),
        ..IdentifyOptions::default()
    };
    println!(
        "{:<14} {:>20} {:>20} {:>20} {:>7}",
        "joint", "A", "B", "C", "fit %"
    );
    let mut on_joint = |result: Result<
        &servoscore::studies::identify::IdentifiedJoint,
        (&str, &str),
    >| match result {
        Ok(j) => println!(
            "{:<14} {:>20} {:>20} {:>20} {:>7.2}",
            j.joint,
            format!("{:.4} ± {:.4}", j.fit.a, j.fit.a_se),
            format!("{:.4} ± {:.4}", j.fit.b, j.fit.b_se),
            format!("{:.4} ± {:.4}", j.fit.c, j.fit.c_se),
            j.fit.fit_percent
        ),
        Err((joint, why)) => println!("{joint:<14} not identified: {why}"),
    };
    let run = identify(&rig, &options, &mut on_joint).map_err(|e| anyhow::anyhow!("{e}"))?;
    std::fs::create_dir_all(&plots)
        .with_context(|| format!("cannot create the plot folder '{}'", plots.display()))?;
    for j in &run.joints {
        let times: Vec<f64> = (1..=j.output.len()).map(|k| k as f64 * j.dt).collect();
        let path = plots.join(format!("identify-{}.svg", j.joint));
        let title = format!(
            "{}: measured angle and the identified model (fit {:.1} %)",
            j.joint, j.fit.fit_percent
        );
        servoscore::judge::plots::two_series_svg(
            &path,
            &title,
            "angle from the start (rad)",
            [
                servoscore::judge::plots::Series {
                    label: "measured",
                    times_s: &times,
                    values: &j.output,
                },
                servoscore::judge::plots::Series {
                    label: "model",
                    times_s: &times,
                    values: &j.fit.simulated,
                },
            ],
        )?;
    }
    write_file_as("model", &output, run.model.to_toml_string().as_bytes())?;
    let data = data_path(&output);
    write_file_as(
        "identification data",
        &data,
        servoscore::studies::identify::data_csv(&run.joints).as_bytes(),
    )?;
    eprintln!(
        "wrote {}, its data {} ({} joint(s), {} not identified) and {} plot(s) in {}",
        output.display(),
        data.display(),
        run.joints.len(),
        run.failed.len(),
        run.joints.len(),
        plots.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Where the identification data goes: beside the model, `<model stem>-data.csv`.
pub fn data_path(model: &Path) -> PathBuf {
    let stem = model
        .file_stem()
        .map_or("model".into(), |s| s.to_string_lossy().into_owned());
    model.with_file_name(format!("{stem}-data.csv"))
}
