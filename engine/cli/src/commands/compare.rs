//! `servoscore compare`: factory, PMM and PMM + feedforward, side by side.

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use servoscore::perform::{PerformError, PerformOptions};
use servoscore::studies::compare::{self, Control};
use servoscore::studies::identify::{IdentifyOptions, identify};

use crate::args::CompareArgs;
use crate::common::{
    compile_options, interrupt_flag, print_gains, read_model, read_score, report, rig, score_name,
    write_file,
};

pub fn run(args: CompareArgs) -> Result<ExitCode> {
    let source = read_score(
        &args.file,
        args.common.rig.as_deref(),
        &args.common.midi,
        args.common.transpose.is_some(),
    )?;
    let rig = rig(args.common.rig.as_deref())?;
    let name = score_name(&args.file);
    let dir = args
        .out
        .unwrap_or_else(|| Path::new("out").join("compare").join(&name));
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the output folder '{}'", dir.display()))?;
    let model = match &args.model {
        Some(path) => read_model(path)?,
        None => {
            eprintln!(
                "no --model: identifying the joints of rig '{}' first (servoscore identify)",
                rig.name
            );
            let options = IdentifyOptions {
                seed: args.seed,
                interrupt: Some(interrupt_flag()),
                ..Default::default()
            };
            let run = identify(&rig, &options, &mut |outcome| match outcome {
                Ok(j) => eprintln!("  {}: fit {:.1} %", j.joint, j.fit.fit_percent),
                Err((joint, why)) => eprintln!("  {joint}: not identified: {why}"),
            })
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            let path = dir.join("model.toml");
            write_file(&path, run.model.to_toml_string().as_bytes())?;
            let data = crate::commands::identify::data_path(&path);
            write_file(
                &data,
                servoscore::studies::identify::data_csv(&run.joints).as_bytes(),
            )?;
            eprintln!("wrote {} and its data {}", path.display(), data.display());
            run.model
        }
    };
    let options = PerformOptions {
        calibration: args.common.calibration.as_deref(),
        compile: compile_options(&args.common),
        seed: args.seed,
        interrupt: Some(interrupt_flag()),
        ..PerformOptions::default()
    };
    let runs = match compare::compare(&source, &rig, &model.model(), &options, &mut |c| {
        eprintln!("playing with {}", c.describe())
    }) {
        Ok(runs) => runs,
        Err(compare::CompareError::Perform(PerformError::Score(diagnostics))) => {
            report(&source, &diagnostics);
            return Ok(ExitCode::from(1));
        }
        Err(e) => anyhow::bail!("{e}"),
    };
    for run in &runs {
        if let Some(why) = &run.stopped {
            eprintln!("{}: {why}", run.control.describe());
        }
        let Some(performed) = &run.performed else {
            continue;
        };
        let gains_path = dir.join(format!("{}-gains.toml", run.control.name()));
        let text = servoscore::files::toml_for_people(&run.gains)
            .context("cannot write the gains as TOML")?;
        write_file(&gains_path, text.as_bytes())?;
        let title = format!(
            "{} ({})",
            performed
                .compiled
                .timeline
                .title
                .clone()
                .unwrap_or_else(|| name.clone()),
            run.control.describe()
        );
        performed.write_outputs(&dir.join(run.control.name()), &title)?;
    }
    if let Some(run) = runs
        .iter()
        .find(|r| r.control == Control::PmmFeedforward && r.performed.is_some())
    {
        eprintln!("PMM + feedforward gains:");
        print_gains(&run.gains);
    }
    let table = compare::to_table(&runs);
    let verdicts = compare::verdicts(&runs);
    let mut text = format!(
        "# {name}: factory gains, PMM and PMM + feedforward\n\nrig {}, seed {}, calibration {}\n\n{table}\n",
        rig.name,
        args.seed
            .map_or("of the rig".to_string(), |s| s.to_string()),
        args.common
            .calibration
            .as_deref()
            .map_or("nominal".to_string(), |p| p.display().to_string())
    );
    for (what, holds) in &verdicts {
        text.push_str(&format!("- [{}] {what}\n", if *holds { "x" } else { " " }));
    }
    print!("{table}");
    for (what, holds) in &verdicts {
        println!("{} {what}", if *holds { "yes:" } else { "NO: " });
    }
    let path = dir.join("comparison.md");
    write_file(&path, text.as_bytes())?;
    eprintln!(
        "wrote {} and each run's outputs in {}",
        path.display(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}
