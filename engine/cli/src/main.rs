//! The `servoscore` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

mod commands;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use servoscore::studies::calibrate;
use servoscore::perform::{PerformError, PerformOptions, perform};
use servoscore::rig::{Rig, RigError};
use servoscore::plugins::{self, PluginSource};
use servoscore::{Diagnostic, SourceFile};
use servoscore_score::{CompileOptions, Transpose, output};
use servoscore_plugin_sdk::Gains;
use servoscore_plugin_sdk::Instrument;

#[derive(Parser)]
#[command(
    name = "servoscore",
    version,
    about = "Compile music scores to robot keyframes and play them on an instrument.",
    after_help = "Examples:\n  servoscore play scores/mary.score\n  servoscore check scores/*.score\n  servoscore compile scores/mary.score --format table\n\nRun `servoscore help <command>` for each command's options."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check scores and report every error and warning; writes nothing.
    #[command(
        after_help = "Examples:\n  servoscore check scores/mary.score\n  servoscore check --strict scores/*.score\n\nExit status: 0 when there are no errors (warnings alone are fine), 1 otherwise."
    )]
    Check {
        /// Score files to check.
        #[arg(required = true, value_name = "FILE")]
        files: Vec<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Compile a score to notes and press/release keyframes on the instrument.
    #[command(
        after_help = "Examples:\n  servoscore compile scores/mary.score --format table\n  servoscore compile scores/mary.score -o mary.json\n  servoscore compile song.score --transpose auto --calibration my-otamatone.toml\n\nThe JSON has `notes` (index, midi, hz, start_s, duration_s, velocity, articulation, line, col, …)\nand `keyframes` (time_s, action = move|press|slide|release, position_mm, note, …)."
    )]
    Compile {
        /// The score file.
        #[arg(value_name = "FILE")]
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
        /// Write the result here (atomically) instead of to standard output.
        #[arg(short = 'o', long = "output", value_name = "OUT")]
        output: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Play a score on the rig (default: the built-in simulated one) and report how it went.
    #[command(
        after_help = "Examples:\n  servoscore play scores/mary.score\n  servoscore play scores/mary.score --out results/mary --seed 3\n  servoscore play song.score --rig my-rig.toml --calibration my-otamatone.toml --gains tuned.toml\n\nWrites into DIR (default out/<score name>/): report.json (per note: index, line, target_hz,\nmeasured_hz, cents_error, onset_error_ms, separated; error_norm_mm y and z; duration_s; wall_s),\nperformance.wav (what the rig heard), run-log.csv (every command and measurement),\nfingertip.svg (y and z, planned against measured) and pitch.svg (pitch heard over the notes).\nPrints a summary table. Exit status 1 when the score has errors or the run stopped early."
    )]
    Play {
        /// The score file.
        #[arg(value_name = "SCORE")]
        file: PathBuf,
        /// PID gains (a TOML file of [[joints]] with joint, kp, ki, kd) instead of the rig's
        /// controller-tuning plugin.
        #[arg(long, value_name = "GAINS")]
        gains: Option<PathBuf>,
        /// Where to write the outputs; default out/<score name>/.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// The simulator's noise seed (overrides the rig's); the same seed gives the same report.
        #[arg(long)]
        seed: Option<u64>,
        /// Play with the gains' feedforward (goals sent each joint's lag early, the servos'
        /// velocity and acceleration feedforward) or without; default: the rig's
        /// `[control] feedforward` (on).
        #[arg(long, value_name = "on|off", value_parser = on_off)]
        feedforward: Option<bool>,
        #[command(flatten)]
        common: Common,
    },
    /// Find where each note is on the instrument by listening (the scale search) and write a
    /// calibration file.
    #[command(
        after_help = "Examples:\n  servoscore calibrate\n  servoscore calibrate --notes c4,d4,e4,g4 -o my-otamatone.toml\n  servoscore calibrate --range c4..c6 --rig my-rig.toml\n  servoscore play scores/mary.score --calibration sim-calibration.toml\n\nFor each pitch: press where the current map says it is, listen, and correct the press position\nwith a PID loop on the pitch error until it stays within ±3 cents; then fit the map through\nthe points, play each pitch again from it (the residuals), and write the file atomically (an\ninterrupted calibration leaves an existing file as it was). Pitches that cannot be reached are\nreported by name and the rest go on. Default: the instrument's whole chromatic range, written\nto <rig name>-calibration.toml. Exit status 1 when no calibration could be made."
    )]
    Calibrate(CalibrateArgs),
    /// Identify each joint's mechanics M(s) = A/(s² + B s + C) on the rig and write a model file.
    #[command(
        after_help = "Examples:\n  servoscore identify\n  servoscore identify --joints l_arm_joint1,l_arm_joint4 -o arm-model.toml\n  servoscore identify --rig my-rig.toml --seconds 60\n\nOne joint at a time, the others holding the rest pose: torque steps (a fraction of the joint's\neffort limit, held 0.2–0.5 s) plus a multisine about the torque that held it; a joint that\nleaves ±0.1 rad of its start is taken back to position control and reported. Each fit is\noutput-error least squares (as MATLAB's tfest); printed with standard errors and fit %, plotted\n(measured against model) into DIR, and written with the rig's motor parameters to MODEL\n(default <rig name>-model.toml), atomically."
    )]
    Identify(IdentifyArgs),
    /// Play a score with the factory gains, PMM gains and PMM with feedforward, and print them
    /// side by side.
    #[command(
        after_help = "Examples:\n  servoscore compare scores/mary.score\n  servoscore compare scores/mary.score --model sim-model.toml --calibration sim-calibration.toml\n  servoscore compare song.score --rig my-rig.toml --out results/compare\n\nWithout --model the rig's joints are identified first (as `servoscore identify`) and the model\nis written into DIR. PMM gains come from the pmm tuner inside the servos' registers, checked on\nthe score's largest move of each joint; PMM + feedforward adds the inverse model's velocity and\nacceleration feedforward and sends each joint's goals its loop's lag early. Writes into DIR\n(default out/compare/<score name>/): model.toml (when identified), <run>-gains.toml and each\nrun's outputs in <run>/ (as `play`), and comparison.md (the table and whether each target of\ndocs/control.md holds). Exit status 1 when a run failed."
    )]
    Compare(CompareArgs),
    /// Serve an emulated Dynamixel servo bus on a pseudo-terminal (the rig's servos, moved by
    /// the simulator's joint dynamics).
    Emulate(commands::emulate::EmulateArgs),
    /// Read a MIDI file and write it as a score you can read and edit.
    Import(commands::midi::ImportArgs),
    /// Write a score's compiled notes as a type-1 MIDI file.
    Export(commands::midi::ExportArgs),
    /// PID gains for each joint from an identified model (`servoscore identify`), by partial
    /// model matching to a third-order reference (the `pmm` tuner) or another tuner.
    #[command(
        after_help = "Examples:\n  servoscore tune --model sim-model.toml -o tuned.toml\n  servoscore tune --model sim-model.toml --form binomial --wm 3\n  servoscore play scores/mary.score --gains tuned.toml\n\n--wm auto picks the fastest reference model for which every gain is ≥ 0, the loop is stable and\nthe servo's PWM stays inside its limit on a 0.2 rad step; an explicit --wm that gives a negative\ngain or an unstable loop is refused, naming the joint and the range that works. Gains are in\nthe servo's controller units (Dynamixel X: KPP = P/128 on the error in counts, I and D per\n1 ms cycle), within the X series' register range unless --gain-limits none."
    )]
    Tune(TuneArgs),
    /// Print the pitch track of a recording (WAV), to check an instrument by ear and by numbers.
    #[command(
        after_help = "Examples:\n  servoscore pitch out/mary/performance.wav\n  servoscore pitch take1.wav --csv take1.csv --plot take1.svg\n\nOne estimate every 10 ms (time at the centre of the analysis window); hz is 0 when unvoiced.\nReads 8/16/24/32-bit integer and 32-bit float WAV, mono or stereo (mixed down), any sample rate.\nThe CSV has the header time_s,hz,note,cents,confidence (note and cents empty when unvoiced)."
    )]
    Pitch {
        /// The recording.
        #[arg(value_name = "FILE.wav")]
        file: PathBuf,
        /// Also write the track as CSV here (atomically).
        #[arg(long, value_name = "OUT")]
        csv: Option<PathBuf>,
        /// Also plot it as SVG here.
        #[arg(long, value_name = "OUT.svg")]
        plot: Option<PathBuf>,
    },
    /// List the built-in plugins and the plugins a rig uses.
    #[command(
        after_help = "Examples:\n  servoscore plugins\n  servoscore plugins --rig rigs/xylophone.toml"
    )]
    Plugins {
        /// The rig file; default: the built-in simulated rig.
        #[arg(long, value_name = "RIG")]
        rig: Option<PathBuf>,
    },
}

#[derive(clap::Args)]
struct Common {
    /// The rig file naming the instrument (and later hardware) plugins; default: the built-in
    /// simulated rig.
    #[arg(long, value_name = "RIG")]
    rig: Option<PathBuf>,
    /// The otamatone calibration file (Hz → stem position); default: the built-in nominal one.
    #[arg(long, value_name = "CAL")]
    calibration: Option<PathBuf>,
    /// Move the melody: `auto` (by octaves into the instrument's range) or a number of semitones.
    #[arg(long, value_name = "auto|N", value_parser = parse_transpose, allow_hyphen_values = true)]
    transpose: Option<Transpose>,
    /// Treat warnings as errors.
    #[arg(long)]
    strict: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Table,
}

fn on_off(text: &str) -> Result<bool, String> {
    match text {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("'{text}': give on or off")),
    }
}

fn parse_transpose(text: &str) -> Result<Transpose, String> {
    if text == "auto" {
        return Ok(Transpose::Auto);
    }
    match text.trim_start_matches('+').parse::<i32>() {
        Ok(n) if n.abs() <= 48 => Ok(Transpose::Semitones(n)),
        _ => Err(format!(
            "expected `auto` or a number of semitones from -48 to 48, found '{text}'"
        )),
    }
}

/// The engine's log on standard error; `SERVOSCORE_LOG=error|warn|info|debug|trace` sets how
/// much (default `warn`). Plugins' log lines arrive here too, under `plugin`.
struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, metadata: &log::Metadata<'_>) -> bool {
        metadata.level() <= log::max_level()
    }

    fn log(&self, record: &log::Record<'_>) {
        if self.enabled(record.metadata()) {
            eprintln!(
                "{}: {}: {}",
                record.level().as_str().to_lowercase(),
                record.target(),
                record.args()
            );
        }
    }

    fn flush(&self) {}
}

fn init_log() {
    static LOG: StderrLog = StderrLog;
    let level = match std::env::var("SERVOSCORE_LOG").as_deref() {
        Ok("error") => log::LevelFilter::Error,
        Ok("info") => log::LevelFilter::Info,
        Ok("debug") => log::LevelFilter::Debug,
        Ok("trace") => log::LevelFilter::Trace,
        Ok("off") => log::LevelFilter::Off,
        _ => log::LevelFilter::Warn,
    };
    if log::set_logger(&LOG).is_ok() {
        log::set_max_level(level);
    }
}

fn main() -> ExitCode {
    init_log();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(1)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Check { files, common } => {
            let mut instrument = instrument(&common)?;
            let mut failed = false;
            let mut warnings = 0;
            for file in &files {
                let source = read_source(file)?;
                let outcome = servoscore_score::compile(&source, &mut *instrument, options(&common));
                report(&source, &outcome.diagnostics);
                warnings += outcome.diagnostics.iter().filter(|d| !d.is_error()).count();
                failed |= outcome.has_errors();
                // Each file starts with a fresh instrument: commands in one score do not leak.
                instrument = self::instrument(&common)?;
            }
            if !failed {
                eprintln!(
                    "checked {} file{}: no errors{}",
                    files.len(),
                    if files.len() == 1 { "" } else { "s" },
                    if warnings > 0 {
                        format!(", {warnings} warning(s)")
                    } else {
                        String::new()
                    }
                );
            }
            Ok(if failed {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::Plugins { rig } => list_plugins(rig.as_deref()),
        Command::Calibrate(args) => calibrate(args),
        Command::Identify(args) => identify(args),
        Command::Compare(args) => compare(args),
        Command::Emulate(args) => commands::emulate::emulate(args),
        Command::Import(args) => commands::midi::import(args),
        Command::Export(args) => commands::midi::export(args),
        Command::Tune(args) => tune(args),
        Command::Pitch { file, csv, plot } => pitch(&file, csv.as_deref(), plot.as_deref()),
        Command::Play {
            file,
            gains,
            out,
            seed,
            feedforward,
            common,
        } => play(&file, gains.as_deref(), out, seed, feedforward, &common),
        Command::Compile {
            file,
            format,
            output: out,
            common,
        } => {
            let mut instrument = instrument(&common)?;
            let source = read_source(&file)?;
            let outcome = servoscore_score::compile(&source, &mut *instrument, options(&common));
            report(&source, &outcome.diagnostics);
            let Some(compiled) = outcome.compiled else {
                return Ok(ExitCode::from(1));
            };
            let text = match format {
                Format::Json => output::to_json(&compiled),
                Format::Table => output::to_table(&compiled),
            };
            match out {
                Some(path) => {
                    servoscore::files::write_atomic(&path, text.as_bytes())
                        .with_context(|| format!("cannot write '{}'", path.display()))?;
                    eprintln!(
                        "wrote {} notes and {} keyframes to {}",
                        compiled.timeline.notes.len(),
                        compiled.keyframes.len(),
                        path.display()
                    );
                }
                None => {
                    use std::io::Write;
                    // A reader that stops early (`| head`) is not an error.
                    match std::io::stdout().lock().write_all(text.as_bytes()) {
                        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                            return Err(e).context("cannot write to standard output");
                        }
                        _ => {}
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn options(common: &Common) -> CompileOptions {
    CompileOptions {
        transpose: common.transpose.unwrap_or_default(),
        strict: common.strict,
    }
}

fn read_source(path: &Path) -> Result<SourceFile> {
    if commands::midi::is_midi(path) {
        return commands::midi::read_midi_source(path);
    }
    let bytes = std::fs::read(path).with_context(|| format!("cannot read '{}'", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "'{}' is not UTF-8 text (invalid byte at offset {}); save it as UTF-8",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })?;
    Ok(SourceFile::new(path.display().to_string(), text))
}

/// The rig from `--rig`, or the built-in simulated one.
fn rig(path: Option<&Path>) -> Result<Rig> {
    match path {
        Some(path) => Rig::load(path).map_err(|e| anyhow::anyhow!("invalid rig\n{}", e.render())),
        None => Ok(Rig::builtin()),
    }
}

/// The rig's instrument; `--calibration` overrides the rig's calibration.
fn instrument(common: &Common) -> Result<Box<dyn Instrument>> {
    rig(common.rig.as_deref())?
        .instrument(common.calibration.as_deref())
        .map_err(|e| match e {
            RigError::Invalid { .. } => anyhow::anyhow!("invalid calibration file\n{}", e.render()),
            other => anyhow::anyhow!("{}", other.render()),
        })
}

/// Reads a gains file; its errors name the file, line and column.
fn read_gains(path: &Path) -> Result<Gains> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the gains file '{}'", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        let source = SourceFile::new(path.display().to_string(), text.clone());
        let d = Diagnostic::error(e.span().unwrap_or(0..0), format!("gains file: {}", e.message().trim()))
            .with_help("a gains file lists [[joints]] tables with joint = \"l_arm_joint1\", kp, ki, kd (controller units: the register value / 128, / 65536, / 16)");
        anyhow::anyhow!("invalid gains file\n{}", source.render(&d))
    })
}

/// `servoscore play`: the whole pipeline, then the outputs and the summary.
fn play(
    file: &Path,
    gains: Option<&Path>,
    out: Option<PathBuf>,
    seed: Option<u64>,
    feedforward: Option<bool>,
    common: &Common,
) -> Result<ExitCode> {
    let source = read_source(file)?;
    let rig = rig(common.rig.as_deref())?;
    let gains = gains.map(read_gains).transpose()?;
    let options = PerformOptions {
        calibration: common.calibration.as_deref(),
        gains,
        compile: options(common),
        seed,
        interrupt: Some(interrupt_flag()),
        feedforward,
    };
    let (performed, stopped) = match perform(&source, &rig, &options) {
        Ok(performed) => (performed, None),
        Err(PerformError::Score(diagnostics)) => {
            report(&source, &diagnostics);
            return Ok(ExitCode::from(1));
        }
        Err(PerformError::Stopped {
            performed,
            cycle,
            time_s,
            reason,
        }) => {
            let message = format!(
                "the performance stopped safely at {time_s:.3} s in the score (cycle {cycle}): {reason}; the finger was lifted and the arm holds its position"
            );
            (*performed, Some(message))
        }
        Err(e) => return Err(anyhow::anyhow!("{e}")),
    };
    report(&source, &performed.diagnostics);
    for adjustment in &performed.trajectory.adjustments {
        eprintln!("note: {}: {adjustment}", source.name());
    }
    let name = file
        .file_stem()
        .map_or("score".to_string(), |s| s.to_string_lossy().into_owned());
    let dir = out.unwrap_or_else(|| Path::new("out").join(&name));
    let title = performed.compiled.timeline.title.clone().unwrap_or(name);
    let arm = servoscore::robot::RobotModel::sciurus17_left_arm();
    let written = servoscore::judge::report::write_outputs(
        &dir,
        &title,
        &performed,
        &arm,
        &nalgebra::Vector3::zeros(),
    )?;
    print!("{}", servoscore::judge::report::to_table(&performed.report));
    eprintln!(
        "wrote {}{}",
        written
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        if stopped.is_some() {
            " (up to the stop)"
        } else {
            ""
        }
    );
    if let Some(message) = stopped {
        eprintln!("error: {message}");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The Ctrl-C flag: set, a run stops safely (the finger is lifted) instead of the engine being
/// killed with the arm wherever it is.
fn interrupt_flag() -> &'static AtomicBool {
    static INTERRUPT: AtomicBool = AtomicBool::new(false);
    if let Err(e) = ctrlc::set_handler(|| INTERRUPT.store(true, Ordering::Relaxed)) {
        log::warn!("Ctrl-C will not stop the run safely: {e}");
    }
    &INTERRUPT
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// The rig file; default: the built-in simulated rig.
    #[arg(long, value_name = "RIG")]
    rig: Option<PathBuf>,
    /// The calibration to start from (its map gives the first guesses); default: the rig's.
    #[arg(long, value_name = "CAL")]
    calibration: Option<PathBuf>,
    /// The notes to find, e.g. c4,d4,e4,g4 (sharps # or s, flats b).
    #[arg(long, value_name = "NOTES", conflicts_with = "range")]
    notes: Option<String>,
    /// Every semitone from one note to another, e.g. c4..c6.
    #[arg(long, value_name = "LOW..HIGH")]
    range: Option<String>,
    /// Where to write the calibration; default <rig name>-calibration.toml.
    #[arg(short = 'o', long = "output", value_name = "CAL")]
    output: Option<PathBuf>,
    /// PID gains for the arm (a TOML file of [[joints]]) instead of the rig's tuning plugin.
    #[arg(long, value_name = "GAINS")]
    gains: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's).
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(clap::Args)]
struct IdentifyArgs {
    /// The rig file; default: the built-in simulated rig.
    #[arg(long, value_name = "RIG")]
    rig: Option<PathBuf>,
    /// The joints to identify, comma-separated; default: all.
    #[arg(long, value_name = "JOINTS", value_delimiter = ',')]
    joints: Vec<String>,
    /// Where to write the model; default <rig name>-model.toml.
    #[arg(short = 'o', long = "output", value_name = "MODEL")]
    output: Option<PathBuf>,
    /// Where to write the plots (identify-<joint>.svg); default out/identify/.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// How long each joint is excited, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// The torque steps' size as a fraction of each joint's effort limit.
    #[arg(long, default_value_t = 0.08)]
    amplitude: f64,
    /// Gains for the joints that hold still (a TOML file of [[joints]]).
    #[arg(long, value_name = "GAINS")]
    gains: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's).
    #[arg(long)]
    seed: Option<u64>,
}

/// `servoscore identify`: excite, fit, report, plot, write the model file.
fn identify(args: IdentifyArgs) -> Result<ExitCode> {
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
    let gains = args.gains.as_deref().map(read_gains).transpose()?;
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
        interrupt: Some(interrupt_flag()),
        ..IdentifyOptions::default()
    };
    println!(
        "{:<14} {:>20} {:>20} {:>20} {:>7}",
        "joint", "A", "B", "C", "fit %"
    );
    let mut on_joint =
        |result: Result<&servoscore::studies::identify::IdentifiedJoint, (&str, &str)>| match result {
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
    servoscore::files::write_atomic(&output, run.model.to_toml_string().as_bytes())
        .with_context(|| format!("cannot write the model '{}'", output.display()))?;
    eprintln!(
        "wrote {} ({} joint(s), {} not identified) and {} plot(s) in {}",
        output.display(),
        run.joints.len(),
        run.failed.len(),
        run.joints.len(),
        plots.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
struct TuneArgs {
    /// The joint model file (`servoscore identify` writes one).
    #[arg(long, value_name = "MODEL")]
    model: PathBuf,
    /// The tuner: `pmm` (partial model matching) or `default` (the factory gains), or a path to
    /// a tuner plugin library.
    #[arg(long, default_value = "pmm")]
    method: String,
    /// The controller structure (pmm): pid, pi-d or i-pd (the latter two need a hardware that
    /// applies them; see docs/control.md).
    #[arg(long, default_value = "pid")]
    structure: String,
    /// The reference form (pmm): itae, itae-gl, binomial, butterworth, bessel, cdm.
    #[arg(long, default_value = "itae")]
    form: String,
    /// The reference model's speed ωm in rad/s, or `auto`.
    #[arg(long, default_value = "auto")]
    wm: String,
    /// Bound the gains to the hardware's registers: dynamixel-x or none.
    #[arg(long, default_value = "dynamixel-x")]
    gain_limits: String,
    /// Accept pi-d or i-pd gains although the hardware applies kp, ki and kd to the error as a
    /// PID (the loop then has the reference's poles but not its zeros; see docs/control.md).
    #[arg(long)]
    allow_structure_mismatch: bool,
    /// Add velocity and acceleration feedforward from the inverse model (pmm; the servo's
    /// Feedforward 1st/2nd Gain). `play` uses it unless --feedforward off.
    #[arg(long)]
    feedforward: bool,
    /// Check the PWM limit on this score's largest move of each joint (planned on --rig)
    /// instead of 0.2 rad in 0.2 s.
    #[arg(long, value_name = "SCORE")]
    score: Option<PathBuf>,
    /// The rig --score is planned on (default: the built-in simulated rig).
    #[arg(long, value_name = "RIG")]
    rig: Option<PathBuf>,
    /// Where to write the gains (TOML, for `play --gains`); default: standard output.
    #[arg(short = 'o', long = "output", value_name = "GAINS")]
    output: Option<PathBuf>,
}

#[derive(clap::Args)]
struct CompareArgs {
    /// The score file.
    #[arg(value_name = "SCORE")]
    file: PathBuf,
    /// The joint model to tune on (`servoscore identify`); default: identify the rig now.
    #[arg(long, value_name = "MODEL")]
    model: Option<PathBuf>,
    /// Where to write the outputs; default out/compare/<score name>/.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's), the same for every run.
    #[arg(long)]
    seed: Option<u64>,
    #[command(flatten)]
    common: Common,
}

/// `servoscore compare`: factory, PMM and PMM + feedforward, side by side.
fn compare(args: CompareArgs) -> Result<ExitCode> {
    use servoscore::studies::compare::{self, Control};
    let source = read_source(&args.file)?;
    let rig = rig(args.common.rig.as_deref())?;
    let name = args
        .file
        .file_stem()
        .map_or("score".to_string(), |s| s.to_string_lossy().into_owned());
    let dir = args
        .out
        .unwrap_or_else(|| Path::new("out").join("compare").join(&name));
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the output folder '{}'", dir.display()))?;
    let model = match &args.model {
        Some(path) => {
            let text = read_source(path)?;
            servoscore::studies::identify::ModelFile::parse(&text)
                .map_err(|d| anyhow::anyhow!("invalid model file\n{}", text.render(&d)))?
        }
        None => {
            eprintln!(
                "no --model: identifying the joints of rig '{}' first (servoscore identify)",
                rig.name
            );
            let options = servoscore::studies::identify::IdentifyOptions {
                seed: args.seed,
                interrupt: Some(interrupt_flag()),
                ..Default::default()
            };
            let run =
                servoscore::studies::identify::identify(&rig, &options, &mut |outcome| match outcome {
                    Ok(j) => eprintln!("  {}: fit {:.1} %", j.joint, j.fit.fit_percent),
                    Err((joint, why)) => eprintln!("  {joint}: not identified: {why}"),
                })
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let path = dir.join("model.toml");
            servoscore::files::write_atomic(&path, run.model.to_toml_string().as_bytes())
                .with_context(|| format!("cannot write '{}'", path.display()))?;
            eprintln!("wrote {}", path.display());
            run.model
        }
    };
    let options = PerformOptions {
        calibration: args.common.calibration.as_deref(),
        compile: options(&args.common),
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
    let arm = servoscore::robot::RobotModel::sciurus17_left_arm();
    for run in &runs {
        let gains_path = dir.join(format!("{}-gains.toml", run.control.name()));
        let text = toml::to_string(&run.gains).context("cannot write the gains as TOML")?;
        servoscore::files::write_atomic(&gains_path, text.as_bytes())
            .with_context(|| format!("cannot write '{}'", gains_path.display()))?;
        let title = format!(
            "{} ({})",
            run.performed
                .compiled
                .timeline
                .title
                .clone()
                .unwrap_or_else(|| name.clone()),
            run.control.describe()
        );
        servoscore::judge::report::write_outputs(
            &dir.join(run.control.name()),
            &title,
            &run.performed,
            &arm,
            &nalgebra::Vector3::zeros(),
        )?;
    }
    if let Some(run) = runs.iter().find(|r| r.control == Control::PmmFeedforward) {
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
    servoscore::files::write_atomic(&path, text.as_bytes())
        .with_context(|| format!("cannot write '{}'", path.display()))?;
    eprintln!(
        "wrote {} and each run's outputs in {}",
        path.display(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The gains as a table on standard error.
fn print_gains(gains: &Gains) {
    eprintln!(
        "{:<14} {:>10} {:>11} {:>10} {:>10} {:>10} {:>8}",
        "joint", "kp", "ki", "kd", "ff vel", "ff acc", "lag ms"
    );
    for g in &gains.joints {
        eprintln!(
            "{:<14} {:>10.4} {:>11.7} {:>10.3} {:>10.2} {:>10.2} {:>8.2}",
            g.joint,
            g.kp,
            g.ki,
            g.kd,
            g.feedforward_velocity,
            g.feedforward_acceleration,
            g.lag_s * 1000.0
        );
    }
}

/// The `[moves]` table of the pmm tuner's configuration: each joint's largest move in `score`
/// as planned on `rig`.
fn moves_config(score: &Path, rig_path: Option<&Path>) -> Result<String> {
    let source = read_source(score)?;
    let rig = rig(rig_path)?;
    match servoscore::studies::compare::largest_moves(&source, &rig, &PerformOptions::default()) {
        Ok(moves) => Ok(servoscore::studies::compare::moves_table(&moves)),
        Err(PerformError::Score(diagnostics)) => {
            report(&source, &diagnostics);
            anyhow::bail!("--score {}: the score has errors", score.display());
        }
        Err(e) => anyhow::bail!("--score {}: {e}", score.display()),
    }
}

/// `servoscore tune`: a model file through a tuner plugin → a gains file.
fn tune(args: TuneArgs) -> Result<ExitCode> {
    let source = read_source(&args.model)?;
    let model = servoscore::studies::identify::ModelFile::parse(&source)
        .map_err(|d| anyhow::anyhow!("invalid model file\n{}", source.render(&d)))?;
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
            if args.allow_structure_mismatch {
                config.push_str("allow_structure_mismatch = true\n");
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
    let tuner = plugins::tuner(&plugin, &config).map_err(|e| {
        let text = e.to_string();
        if text.contains("allow_structure_mismatch") {
            anyhow::anyhow!("{text} (on the command line: --allow-structure-mismatch)")
        } else {
            anyhow::anyhow!("{text}")
        }
    })?;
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
        toml::to_string(&gains).context("cannot write the gains as TOML")?
    );
    match &args.output {
        Some(path) => {
            servoscore::files::write_atomic(path, text.as_bytes())
                .with_context(|| format!("cannot write '{}'", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// A note name for `--notes` / `--range`, as a MIDI number.
fn note_arg(flag: &str, name: &str) -> Result<i32> {
    servoscore_plugin_sdk::pitch::parse_note_name(name).ok_or_else(|| {
        anyhow::anyhow!(
            "{flag}: '{name}' is not a note; write a letter a–g, optional # or b, and an octave, e.g. c4, f#3, bb4"
        )
    })
}

/// The targets `--notes` or `--range` ask for (empty: the instrument's range).
fn targets(notes: Option<&str>, range: Option<&str>) -> Result<Vec<calibrate::Target>> {
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    if let Some(notes) = notes {
        let mut targets = Vec::new();
        for name in notes.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let midi = note_arg("--notes", name)?;
            if !targets
                .iter()
                .any(|t: &calibrate::Target| t.name == calibrate::Target::note(midi, a4).name)
            {
                targets.push(calibrate::Target::note(midi, a4));
            }
        }
        anyhow::ensure!(
            !targets.is_empty(),
            "--notes: name at least one note, e.g. c4,d4,e4,g4"
        );
        return Ok(targets);
    }
    if let Some(range) = range {
        let (low, high) = range.split_once("..").ok_or_else(|| {
            anyhow::anyhow!("--range: '{range}' is not a range; write LOW..HIGH, e.g. c4..c6")
        })?;
        let (low, high) = (note_arg("--range", low)?, note_arg("--range", high)?);
        return Ok(calibrate::chromatic(low, high, a4));
    }
    Ok(Vec::new())
}

/// `servoscore calibrate`: the scale search, with a progress bar, then the file.
fn calibrate(args: CalibrateArgs) -> Result<ExitCode> {
    let rig = rig(args.rig.as_deref())?;
    let targets = targets(args.notes.as_deref(), args.range.as_deref())?;
    let gains = args.gains.as_deref().map(read_gains).transpose()?;
    let output = args
        .output
        .unwrap_or_else(|| PathBuf::from(format!("{}-calibration.toml", rig.name)));
    let options = calibrate::CalibrateOptions {
        targets,
        calibration: args.calibration.as_deref(),
        gains,
        seed: args.seed,
        search: calibrate::SearchSettings::default(),
        interrupt: Some(interrupt_flag()),
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>9} [{bar:32}] {pos}/{len} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    // Each result is a line above the bar; without a terminal (the bar hidden) a plain line.
    let say = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    let mut on_event = |event: calibrate::Event<'_>| match event {
        calibrate::Event::Searching { total } => {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_prefix("searching");
            say(format!("searching {total} pitch(es) on rig '{}'", rig.name));
        }
        calibrate::Event::Searched { outcome, .. } => {
            bar.inc(1);
            match outcome {
                Ok(f) => {
                    bar.set_message(f.target.name.clone());
                    say(format!(
                        "  {:<4} {:>8.2} Hz  found at {:>7.2} mm  {:>+5.1} cents  spread {:.2}  {} step(s)  {:.1} s",
                        f.target.name,
                        f.target.hz,
                        f.position_mm,
                        f.cents_error,
                        f.spread_cents,
                        f.steps,
                        f.search_s
                    ));
                }
                Err(m) => {
                    bar.set_message(m.target.name.clone());
                    say(format!("  {:<4} not found: {}", m.target.name, m.reason));
                }
            }
        }
        calibrate::Event::Checking { total } => {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_prefix("checking");
            say(format!("checking the fitted map at {total} pitch(es)"));
        }
        calibrate::Event::Checked { checked, .. } => {
            bar.inc(1);
            bar.set_message(checked.target.name.clone());
            say(match checked.residual_cents {
                Some(r) => format!(
                    "  {:<4} at {:>7.2} mm  {:>+5.1} cents{}",
                    checked.target.name,
                    checked.position_mm,
                    r,
                    if r.abs() > options.search.tolerance_cents {
                        "  (outside the tolerance)"
                    } else {
                        ""
                    }
                ),
                None => format!(
                    "  {:<4} at {:>7.2} mm  no sound",
                    checked.target.name, checked.position_mm
                ),
            });
        }
    };
    let result = calibrate::calibrate(&rig, &options, &mut on_event);
    bar.finish_and_clear();
    let run = match result {
        Ok(run) => run,
        Err(e) => {
            if output.exists() {
                eprintln!("{} was left as it was", output.display());
            }
            return Err(anyhow::anyhow!("{e}"));
        }
    };
    servoscore::files::write_atomic(&output, run.calibration.to_toml_string().as_bytes())
        .with_context(|| format!("cannot write the calibration '{}'", output.display()))?;
    let tolerance = options.search.tolerance_cents;
    let outside = run
        .checked
        .iter()
        .filter(|c| c.residual_cents.is_none_or(|r| r.abs() > tolerance))
        .count();
    println!(
        "wrote {}: {} point(s), {} not found, check {}",
        output.display(),
        run.found.len(),
        run.missed.len(),
        match run.worst_residual_cents() {
            Some(worst) if outside == 0 => format!("within ±{tolerance} cents (worst {worst:.1})"),
            _ => format!("{outside} point(s) outside ±{tolerance} cents"),
        }
    );
    for m in &run.missed {
        println!("  not found: {m}");
    }
    println!(
        "play with it: servoscore play SCORE --calibration {}{}",
        output.display(),
        args.rig
            .as_deref()
            .map(|r| format!(" --rig {}", r.display()))
            .unwrap_or_default()
    );
    Ok(ExitCode::SUCCESS)
}

/// `servoscore pitch`: a recording's pitch track, printed, and as CSV and SVG on request.
fn pitch(file: &Path, csv: Option<&Path>, plot: Option<&Path>) -> Result<ExitCode> {
    use servoscore_plugin_sdk::pitch::{hz_to_midi, note_name};
    use std::fmt::Write as _;
    let (samples, rate) = servoscore::judge::audio::read_wav(file)?;
    anyhow::ensure!(
        !samples.is_empty(),
        "'{}' holds no audio samples; record something and try again",
        file.display()
    );
    let rate = f64::from(rate);
    let settings = servoscore_listen::DetectorSettings::otamatone(rate);
    let track = servoscore_listen::pitch_track(&samples, rate, 0.010, &settings)
        .map_err(|e| anyhow::anyhow!("cannot analyse '{}': {e}", file.display()))?;
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    let mut table = String::from("time_s,hz,note,cents,confidence\n");
    for e in &track {
        if e.hz > 0.0 {
            let midi = hz_to_midi(e.hz, a4);
            let _ = writeln!(
                table,
                "{:.4},{:.3},{},{:+.1},{:.3}",
                e.time_s,
                e.hz,
                note_name(midi.round()),
                (midi - midi.round()) * 100.0,
                e.confidence
            );
        } else {
            let _ = writeln!(table, "{:.4},0,,,{:.3}", e.time_s, e.confidence);
        }
    }
    if let Some(path) = csv {
        servoscore::files::write_atomic(path, table.as_bytes())
            .with_context(|| format!("cannot write '{}'", path.display()))?;
    }
    if let Some(path) = plot {
        let times: Vec<f64> = track.iter().map(|e| e.time_s).collect();
        let hz: Vec<f64> = track.iter().map(|e| e.hz).collect();
        let title = format!("pitch of {}", file.display());
        servoscore::judge::plots::pitch_svg(path, &title, &times, &hz, &[])?;
    }
    {
        use std::io::Write;
        let text = table.replace(',', "\t");
        match std::io::stdout().lock().write_all(text.as_bytes()) {
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                return Err(e).context("cannot write to standard output");
            }
            _ => {}
        }
    }
    let voiced: Vec<f64> = track.iter().filter(|e| e.hz > 0.0).map(|e| e.hz).collect();
    eprintln!(
        "{}: {:.2} s at {} Hz, {} estimates, {:.0} % voiced{}",
        file.display(),
        samples.len() as f64 / rate,
        rate,
        track.len(),
        100.0 * voiced.len() as f64 / track.len().max(1) as f64,
        if voiced.is_empty() {
            String::new()
        } else {
            let mut sorted = voiced.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            format!(
                ", median {median:.2} Hz ({})",
                note_name(hz_to_midi(median, a4))
            )
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// `servoscore plugins`: every built-in plugin, then what the rig uses.
fn list_plugins(rig_path: Option<&Path>) -> Result<ExitCode> {
    let rig = rig(rig_path)?;
    println!(
        "{:<18} {:<12} {:<9} {:<4} origin",
        "kind", "name", "version", "ABI"
    );
    for m in plugins::builtin_plugins() {
        println!(
            "{:<18} {:<12} {:<9} {:<4} {}",
            m.kind.to_string(),
            m.name,
            m.version,
            m.abi_version,
            m.origin
        );
    }
    println!(
        "\nrig '{}' ({}){}",
        rig.name,
        rig.origin,
        if rig.description.is_empty() {
            String::new()
        } else {
            format!(": {}", rig.description)
        }
    );
    let mut failed = false;
    let uses = [
        ("instrument", Some(&rig.instrument)),
        ("tuning", rig.tuning.as_ref()),
        ("hardware", rig.hardware.as_ref()),
    ];
    for (role, plugin) in uses {
        let Some(plugin) = plugin else {
            println!("  {role:<11} (none)");
            continue;
        };
        match &plugin.source {
            PluginSource::Builtin(name) => {
                let known = plugins::builtin_plugins().iter().any(|m| &m.name == name);
                let note = if known {
                    "built-in"
                } else {
                    "not available in this build"
                };
                println!("  {role:<11} {name} ({note})");
            }
            PluginSource::Path(path) => match plugins::load_library(path) {
                Ok(m) => println!(
                    "  {role:<11} {} {} ({} plugin, ABI {}, SDK {}) from {}",
                    m.name, m.version, m.kind, m.abi_version, m.sdk_version, m.origin
                ),
                Err(e) => {
                    failed = true;
                    println!("  {role:<11} error: {e}");
                }
            },
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Shows at most this many diagnostics per file; the rest are counted.
const MAX_SHOWN: usize = 200;

fn report(source: &SourceFile, diagnostics: &[Diagnostic]) {
    for d in diagnostics.iter().take(MAX_SHOWN) {
        eprintln!("{}", source.render(d));
    }
    if diagnostics.len() > MAX_SHOWN {
        let hidden = &diagnostics[MAX_SHOWN..];
        let errors = hidden.iter().filter(|d| d.is_error()).count();
        eprintln!(
            "… and {} more in {} ({errors} errors, {} warnings): fix the first ones and check again",
            hidden.len(),
            source.name(),
            hidden.len() - errors
        );
    }
}
