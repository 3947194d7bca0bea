//! Every clap definition of the `servoscore` command line: the commands, their arguments and
//! the value parsers. Nothing here runs anything; `main` parses, `commands::*::run` acts.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};
use servoscore_score::Transpose;
use servoscore_score::import::Format as FileFormat;

#[derive(Parser)]
#[command(
    name = "servoscore",
    version,
    about = "Compile music scores to robot keyframes and play them on an instrument.",
    after_help = "Examples:\n  servoscore play scores/mary.score\n  servoscore check scores/*.score\n  servoscore compile scores/mary.score --format table\n\nRun `servoscore help <command>` for each command's options."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Check scores and report every error and warning; writes nothing.
    #[command(
        after_help = "Examples:\n  servoscore check scores/mary.score\n  servoscore check --strict scores/*.score\n\nExit status: 0 when there are no errors (warnings alone are fine), 1 otherwise."
    )]
    Check(CheckArgs),
    /// Compile a score to notes and press/release keyframes on the instrument.
    #[command(
        after_help = "Examples:\n  servoscore compile scores/mary.score --format table\n  servoscore compile scores/mary.score -o mary.json\n  servoscore compile song.score --transpose auto --calibration my-otamatone.toml\n\nThe JSON has `notes` (index, midi, hz, start_s, duration_s, velocity, articulation, line, col, …)\nand `keyframes` (time_s, action = move|press|slide|release, position_mm, note, …)."
    )]
    Compile(CompileArgs),
    /// Play a score on the rig (default: the built-in simulated one) and report how it went.
    #[command(
        after_help = "Examples:\n  servoscore play scores/mary.score\n  servoscore play scores/mary.score --out results/mary --seed 3\n  servoscore play song.score --rig my-rig.toml --calibration my-otamatone.toml --gains tuned.toml\n\nWrites into DIR (default out/<score name>/): report.json (per note: index, line, target_hz,\nmeasured_hz, cents_error, onset_error_ms, separated; error_norm_mm y and z; duration_s; wall_s),\nperformance.wav (what the rig heard), run-log.csv (every command and measurement),\nfingertip.svg (y and z, planned against measured) and pitch.svg (pitch heard over the notes).\nPrints a summary table. Exit status 1 when the score has errors or the run stopped early."
    )]
    Play(PlayArgs),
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
    Emulate(EmulateArgs),
    /// Read a MIDI file and write it as a score you can read and edit.
    Import(ImportArgs),
    /// Write a score's compiled notes as a type-1 MIDI file.
    Export(ExportArgs),
    /// PID gains for each joint from an identified model (`servoscore identify`), by partial
    /// model matching to a third-order reference (the `pmm` tuner) or another tuner.
    #[command(
        after_help = "Examples:\n  servoscore tune --model sim-model.toml -o tuned.toml\n  servoscore tune --model sim-model.toml --form binomial --wm 3\n  servoscore play scores/mary.score --gains tuned.toml\n\n--wm auto picks the fastest reference model for which every gain is ≥ 0, the loop is stable and\nthe servo's PWM stays inside its limit on a minimum-jerk move of 0.2 rad in 0.2 s (--score: each\njoint's largest move in that score) and within the sampling limit (ωm·T ≤ 0.3), and says per joint\nwhich of these bound it; an explicit --wm that gives a negative gain or an unstable loop is\nrefused, naming the joint and the range that works. Gains are in\nthe servo's controller units (Dynamixel X: KPP = P/128 on the error in counts, I and D per\n1 ms cycle), within the X series' register range unless --gain-limits none."
    )]
    Tune(TuneArgs),
    /// Print the pitch track of a recording (WAV), to check an instrument by ear and by numbers.
    #[command(
        after_help = "Examples:\n  servoscore pitch out/mary/performance.wav\n  servoscore pitch take1.wav --csv take1.csv --plot take1.svg\n  servoscore pitch take1.wav --score scores/mary.score --score-at 1.5\n\nWith --score the track is score-informed (each note searched near its written pitch, so the\nprevious note ringing on or an octave is not taken for it; a wrong note is still heard wrong)\nand each note's held pitch is judged against the score on standard error.\nOne estimate every 10 ms (time at the centre of the analysis window); hz is 0 when unvoiced.\nReads 8/16/24/32-bit integer and 32-bit float WAV, mono or stereo (mixed down), any sample rate.\nThe CSV has the header time_s,hz,note,cents,confidence (note and cents empty when unvoiced)."
    )]
    Pitch(PitchArgs),
    /// List the audio input devices (microphones) with their sample rates and channels.
    #[command(
        after_help = "Examples:\n  servoscore devices\n  servoscore listen --device 1\n\nNeeds a build with --features microphone (see docs/microphone.md)."
    )]
    Devices,
    /// A live tuner: listen to an input device and show the note, cents, confidence and level
    /// 20 times a second.
    #[command(
        after_help = "Examples:\n  servoscore listen\n  servoscore listen --device \"USB Audio\" --channel 0 --seconds 10 --record take.wav\n  servoscore listen --rig rigs/xylophone.toml\n\nThe detector listens over the range of the rig's instrument. On a terminal one line is\nrewritten in place; otherwise one line per update. Ctrl-C stops (and still writes --record).\nNeeds a build with --features microphone (see docs/microphone.md)."
    )]
    Listen(ListenArgs),
    /// Measure an audio path's round trip: clicks played through an output and heard on an
    /// input (what a rig's [audio] latency_ms takes off).
    #[command(
        after_help = "Examples:\n  servoscore roundtrip\n  servoscore roundtrip --rig my-rig.toml --output \"USB Audio\"\n  servoscore roundtrip --device 2 --output 3 --clicks 20\n  servoscore roundtrip --emulator /tmp/bus.toml --rig rig-with-audio.toml\n\nPlays a click every half second through --output, a millisecond at a time as the emulator\nplays its instrument, and finds each in the input's audio: heard (its capture time) less made.\nWith --rig the input is the rig's [audio] with its latency_ms already taken off, so the result\nis what is left to correct (near 0 once it is right). With --emulator the running emulator\nclicks in its own sound out (`servoscore emulate --sound-out`), and latency_ms is the round\ntrip; for a real instrument, click through a loop-back cable or a speaker by the instrument and\ntake the output's own latency off (see docs/microphone.md). Needs --features microphone."
    )]
    Roundtrip(RoundtripArgs),
    /// Serve the simulated arm as a ROS 2 robot: a JointTrajectoryController, /joint_states
    /// and its otamatone's sound, for a rig with the `ros2` hardware plugin.
    #[command(name = "ros2-sim")]
    Ros2Sim(Ros2SimArgs),
    /// Listen to a ROS 2 robot's sound on another machine and publish the pitch track as a topic
    #[command(name = "ros2-listen")]
    Ros2Listen(Ros2ListenArgs),
    /// List the built-in plugins, the plugin search path and the plugins a rig uses; check or
    /// install a plugin library.
    #[command(
        after_help = "Examples:\n  servoscore plugins\n  servoscore plugins --rig rigs/xylophone.toml\n  servoscore plugins check target/release/libmarimba.so\n  servoscore plugins check sim --config sim-config.toml\n  servoscore plugins install target/release/libmarimba.so\n\nA rig's plugin = \"NAME\" is a built-in plugin, else lib<NAME>.so (or <NAME>.so) found in the\nfolders of $SERVOSCORE_PLUGIN_PATH, then $XDG_DATA_HOME/servoscore/plugins (default\n~/.local/share/servoscore/plugins), then beside the servoscore binary. See docs/plugins.md."
    )]
    Plugins(PluginsArgs),
    /// Write a new plugin crate (instrument, tuner or hardware) that builds outside this
    /// repository: Cargo.toml, a skeleton of every trait method, a test, a README and a rig.
    #[command(
        name = "new-plugin",
        after_help = "Examples:\n  servoscore new-plugin marimba --kind instrument\n  servoscore new-plugin my-tuner --kind tuner --dir ~/src\n  servoscore new-plugin my-arm --kind hardware --sdk ~/servoscore/plugins/sdk\n\nWrites DIR/NAME/ (DIR default: the current folder) and refuses to touch an existing folder. The\nSDK dependency is a path: --sdk, else this servoscore's own plugins/sdk when it still exists;\nthe README says how to use git instead. Then: cd NAME && cargo build --release &&\nservoscore plugins install target/release/libNAME.so (docs/plugins.md, from zero to a played note)."
    )]
    NewPlugin(NewPluginArgs),
}

// The options every score-compiling command shares.
#[derive(clap::Args)]
pub struct Common {
    /// The rig file naming the instrument (and later hardware) plugins; default: the built-in
    /// simulated rig.
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// The otamatone calibration file (Hz → stem position); default: the built-in nominal one.
    #[arg(long, value_name = "CAL")]
    pub calibration: Option<PathBuf>,
    /// Move the melody: `auto` (by octaves into the instrument's range) or a number of semitones.
    #[arg(long, value_name = "auto|N", value_parser = parse_transpose, allow_hyphen_values = true)]
    pub transpose: Option<Transpose>,
    /// Treat warnings as errors.
    #[arg(long)]
    pub strict: bool,
    #[command(flatten)]
    pub midi: MidiArgs,
}

/// How a MIDI file is read and its melody chosen: `import`, and every command that takes a
/// score and is given a MIDI file (`check`, `compile`, `play`, `compare`, `export`).
#[derive(clap::Args, Clone, Default)]
#[command(next_help_heading = "MIDI files")]
pub struct MidiArgs {
    /// Take the melody from this track (counting from 1; all its channels unless --channel).
    #[arg(long, value_name = "N")]
    pub track: Option<usize>,
    /// Take the melody from this channel (1–16; channel 10 is drums).
    #[arg(long, value_name = "N")]
    pub channel: Option<u8>,
    /// Format 2 files: which sequence to read (counting from 1); default the first with notes.
    #[arg(long, value_name = "N")]
    pub sequence: Option<usize>,
    /// Which note plays when several sound at once (MIDI), or which note of a chord is kept
    /// (ABC, MusicXML).
    #[arg(long, value_enum, default_value_t = PriorityArg::Highest)]
    pub priority: PriorityArg,
    /// Let the automatic choice take channel 10 (drums) too.
    #[arg(long)]
    pub drums: bool,
    /// Ignore the sustain pedal (controller 64): notes end at their note-off.
    #[arg(long)]
    pub no_sustain: bool,
    #[command(flatten)]
    pub notation: NotationArgs,
}

/// Which tune, part, voice and staff of an ABC or MusicXML file: `import`, and every command
/// given one.
#[derive(clap::Args, Clone, Default)]
#[command(next_help_heading = "ABC and MusicXML files")]
pub struct NotationArgs {
    /// ABC: the tune, its X: number or a part of its title (case ignored); default the first.
    /// `servoscore import FILE.abc --list` lists them.
    #[arg(long, value_name = "X")]
    pub tune: Option<String>,
    /// MusicXML: the part, its id (P1), its name (case ignored) or its place counting from 1;
    /// default the first a melody instrument plays, else the first. `servoscore import
    /// FILE.musicxml --list` lists them.
    #[arg(long, value_name = "PART")]
    pub part: Option<String>,
    /// The voice: ABC's V: id or its place counting from 1, MusicXML's voice number; default
    /// the first with notes.
    #[arg(long, value_name = "V")]
    pub voice: Option<String>,
    /// MusicXML: the staff of a part on several (a keyboard's 1 or 2); default every staff.
    #[arg(long, value_name = "N")]
    pub staff: Option<u32>,
}

impl MidiArgs {
    /// The MIDI options given (for saying that they do not apply to a score file).
    pub fn given(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        if self.track.is_some() {
            out.push("--track");
        }
        if self.channel.is_some() {
            out.push("--channel");
        }
        if self.sequence.is_some() {
            out.push("--sequence");
        }
        if !matches!(self.priority, PriorityArg::Highest) {
            out.push("--priority");
        }
        if self.drums {
            out.push("--drums");
        }
        if self.no_sustain {
            out.push("--no-sustain");
        }
        out
    }
}

impl NotationArgs {
    /// The options given that do not apply to a file of `format` (every one for another kind
    /// of file, `None`), for saying so.
    pub fn given_but_not_for(&self, format: Option<FileFormat>) -> Vec<&'static str> {
        let abc = matches!(format, Some(FileFormat::Abc));
        let xml = matches!(format, Some(FileFormat::MusicXml | FileFormat::Mxl));
        let mut out = Vec::new();
        if self.tune.is_some() && !abc {
            out.push("--tune");
        }
        if self.part.is_some() && !xml {
            out.push("--part");
        }
        if self.voice.is_some() && !abc && !xml {
            out.push("--voice");
        }
        if self.staff.is_some() && !xml {
            out.push("--staff");
        }
        out
    }
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Score files to check.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    #[command(flatten)]
    pub common: Common,
}

#[derive(clap::Args)]
pub struct CompileArgs {
    /// The score file.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    pub format: Format,
    /// Write the result here (atomically) instead of to standard output.
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    pub output: Option<PathBuf>,
    #[command(flatten)]
    pub common: Common,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Format {
    Json,
    Table,
}

#[derive(clap::Args)]
pub struct PlayArgs {
    /// The score file.
    #[arg(value_name = "SCORE")]
    pub file: PathBuf,
    /// PID gains (a TOML file of [[joints]] with joint, kp, ki, kd) instead of the rig's
    /// controller-tuning plugin.
    #[arg(long, value_name = "GAINS")]
    pub gains: Option<PathBuf>,
    /// Where to write the outputs; default out/<score name>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's); the same seed gives the same report.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Play with the gains' feedforward (goals sent each joint's lag early, the servos'
    /// velocity and acceleration feedforward) or without; default: the rig's
    /// `[control] feedforward` (on).
    #[arg(long, value_name = "on|off", value_parser = on_off)]
    pub feedforward: Option<bool>,
    #[command(flatten)]
    pub common: Common,
}

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The rig file; default: the built-in simulated rig.
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// The calibration to start from (its map gives the first guesses); default: the rig's.
    #[arg(long, value_name = "CAL")]
    pub calibration: Option<PathBuf>,
    /// The notes to find, e.g. c4,d4,e4,g4 (sharps # or s, flats b).
    #[arg(long, value_name = "NOTES", conflicts_with = "range")]
    pub notes: Option<String>,
    /// Every semitone from one note to another, e.g. c4..c6.
    #[arg(long, value_name = "LOW..HIGH")]
    pub range: Option<String>,
    /// Where to write the calibration; default <rig name>-calibration.toml.
    #[arg(short = 'o', long = "output", value_name = "CAL")]
    pub output: Option<PathBuf>,
    /// PID gains for the arm (a TOML file of [[joints]]) instead of the rig's tuning plugin.
    #[arg(long, value_name = "GAINS")]
    pub gains: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's).
    #[arg(long)]
    pub seed: Option<u64>,
}

#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// The rig file; default: the built-in simulated rig.
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// The joints to identify, comma-separated; default: all.
    #[arg(long, value_name = "JOINTS", value_delimiter = ',')]
    pub joints: Vec<String>,
    /// Where to write the model; default <rig name>-model.toml.
    #[arg(short = 'o', long = "output", value_name = "MODEL")]
    pub output: Option<PathBuf>,
    /// Where to write the plots (identify-<joint>.svg); default out/identify/.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// How long each joint is excited, s.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// The torque steps' size as a fraction of each joint's effort limit.
    #[arg(long, default_value_t = 0.08)]
    pub amplitude: f64,
    /// Gains for the joints that hold still (a TOML file of [[joints]]).
    #[arg(long, value_name = "GAINS")]
    pub gains: Option<PathBuf>,
    /// Excite each joint with torque goals (open loop) where the hardware takes them, instead
    /// of position steps with the servo's measured torque as the input (the default, which
    /// stays unbiased on a joint that the other joints' servos give with).
    #[arg(long)]
    pub open_loop: bool,
    /// The simulator's noise seed (overrides the rig's).
    #[arg(long)]
    pub seed: Option<u64>,
}

#[derive(clap::Args)]
pub struct CompareArgs {
    /// The score file.
    #[arg(value_name = "SCORE")]
    pub file: PathBuf,
    /// The joint model to tune on (`servoscore identify`); default: identify the rig now.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// Where to write the outputs; default out/compare/<score name>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The simulator's noise seed (overrides the rig's), the same for every run.
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub common: Common,
}

#[derive(clap::Args)]
pub struct TuneArgs {
    /// The joint model file (`servoscore identify` writes one).
    #[arg(long, value_name = "MODEL")]
    pub model: PathBuf,
    /// The tuner: `pmm` (partial model matching) or `default` (the factory gains), or a path to
    /// a tuner plugin library.
    #[arg(long, default_value = "pmm")]
    pub method: String,
    /// The controller structure (pmm): pid, pi-d or i-pd. PI-D and I-PD run on PID servos as
    /// PID with a reference prefilter that the gains carry and the engine applies (see
    /// docs/control.md).
    #[arg(long, default_value = "pid")]
    pub structure: String,
    /// The reference form (pmm): itae, itae-gl, binomial, butterworth, bessel, cdm.
    #[arg(long, default_value = "itae")]
    pub form: String,
    /// The reference model's speed ωm in rad/s, or `auto`.
    #[arg(long, default_value = "auto")]
    pub wm: String,
    /// Bound the gains to the hardware's registers: dynamixel-x or none.
    #[arg(long, default_value = "dynamixel-x")]
    pub gain_limits: String,
    /// No longer needed (pi-d and i-pd come with their prefilter); accepted so that older
    /// scripts run.
    #[arg(long, hide = true)]
    pub allow_structure_mismatch: bool,
    /// Raise a slower integral to Ki = Kp / S, so that a static load (the arm's weight, the
    /// ribbon) is taken up within seconds; the joints it raises get a reference prefilter that
    /// keeps the exact matching, and the printed table and the gains file flag them. 0: the
    /// matched Ki, however slow (minutes on a joint with no spring).
    #[arg(long, value_name = "S", default_value_t = 3.0)]
    pub max_integral_time: f64,
    /// Raise the integral without the prefilter: the loop then keeps the moments it has, not
    /// the reference's (flagged per joint).
    #[arg(long)]
    pub no_prefilter: bool,
    /// Add velocity and acceleration feedforward from the inverse model (pmm; the servo's
    /// Feedforward 1st/2nd Gain). `play` uses it unless --feedforward off.
    #[arg(long)]
    pub feedforward: bool,
    /// Check the PWM limit on this score's largest move of each joint (planned on --rig)
    /// instead of 0.2 rad in 0.2 s.
    #[arg(long, value_name = "SCORE")]
    pub score: Option<PathBuf>,
    /// The rig --score is planned on (default: the built-in simulated rig).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// Where to write the gains (TOML, for `play --gains`); default: standard output.
    #[arg(short = 'o', long = "output", value_name = "GAINS")]
    pub output: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct ListenArgs {
    /// The input: `default`, an index or a name from `servoscore devices`.
    #[arg(long, value_name = "D", default_value = "default")]
    pub device: String,
    /// Listen to one channel (from 0) instead of the mix of all.
    #[arg(long, value_name = "C")]
    pub channel: Option<u16>,
    /// Ask the device for this sample rate, Hz (default: its own).
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<u32>,
    /// Input latency to subtract from the audio's times, ms (see docs/microphone.md).
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub latency_ms: f64,
    /// Listen over the range of this rig's instrument (default: the built-in rig's otamatone).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// Keep what was heard as a WAV file (written atomically at the end).
    #[arg(long, value_name = "take.wav")]
    pub record: Option<PathBuf>,
    /// Stop after this many seconds of audio (default: at Ctrl-C).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
}

#[derive(clap::Args)]
pub struct RoundtripArgs {
    /// Listen through this rig's [audio] input (its device, channel, rate and latency_ms).
    #[arg(long, value_name = "RIG", conflicts_with_all = ["device", "channel", "sample_rate"])]
    pub rig: Option<PathBuf>,
    /// The input: `default`, an index or a name from `servoscore devices`.
    #[arg(long, value_name = "D")]
    pub device: Option<String>,
    /// Listen to one channel (from 0) instead of the mix of all.
    #[arg(long, value_name = "C")]
    pub channel: Option<u16>,
    /// Ask the input for this sample rate, Hz.
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<u32>,
    /// The output to click through: `default`, an index or a name.
    #[arg(
        long,
        value_name = "D",
        default_value = "default",
        conflicts_with = "emulator"
    )]
    pub output: String,
    /// Have the running emulator click, in its own sound out (`servoscore emulate
    /// --sound-out`; its bus file, default $SERVOSCORE_EMULATOR or the usual place): the round
    /// trip of the very path a rig then hears the emulated instrument through.
    #[arg(long, value_name = "BUS_FILE", num_args = 0..=1)]
    pub emulator: Option<Option<PathBuf>>,
    /// How many clicks.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub clicks: usize,
}

#[derive(clap::Args)]
pub struct PitchArgs {
    /// The recording.
    #[arg(value_name = "FILE.wav")]
    pub file: PathBuf,
    /// Also write the track as CSV here (atomically).
    #[arg(long, value_name = "OUT")]
    pub csv: Option<PathBuf>,
    /// Also plot it as SVG here.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Listen over the range of this rig's instrument (default: the built-in rig's otamatone).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// Listen over this instrument family's range instead of the rig's instrument: otamatone,
    /// voice, violin, viola, cello, double-bass, flute, oboe, clarinet, bassoon, saxophone,
    /// trumpet.
    #[arg(long, value_name = "NAME")]
    pub instrument: Option<String>,
    /// The lowest fundamental to listen for, Hz (instead of the instrument's; e.g. 55 for a
    /// bassoon's B♭1).
    #[arg(long, value_name = "HZ")]
    pub min_hz: Option<f64>,
    /// The highest fundamental to listen for, Hz (instead of the instrument's range).
    #[arg(long, value_name = "HZ")]
    pub max_hz: Option<f64>,
    /// Analyse the samples as they are: no DC removal, no hum cancelling, no level change
    /// (by default a recording goes through the microphone front end first, docs/microphone.md).
    #[arg(long)]
    pub raw: bool,
    /// The score the recording plays (any format `check` reads: .score, MIDI, ABC, MusicXML):
    /// listen score-informed, each note searched near its written pitch, and judge each note.
    #[arg(long, value_name = "SCORE")]
    pub score: Option<PathBuf>,
    /// Where in the recording the score's time 0 is, s (with --score).
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 0.0,
        requires = "score"
    )]
    pub score_at: f64,
    /// Also write where notes begin as CSV here (onset_s): attacks from the spectral flux,
    /// slurred changes from the pitch track (docs/pitch-detection.md, "Onsets").
    #[arg(long, value_name = "OUT")]
    pub onsets: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct PluginsArgs {
    #[command(subcommand)]
    pub action: Option<PluginsAction>,
    /// The rig file; default: the built-in simulated rig.
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum PluginsAction {
    /// Load a plugin and run a short conformance pass for its kind; exit status 1 on a failure.
    #[command(
        after_help = "Examples:\n  servoscore plugins check target/release/libmarimba.so\n  servoscore plugins check xylophone\n  servoscore plugins check sim --config sim-config.toml\n\nPrints its kind, name, versions, ABI, panic strategy and the configuration keys it declares,\nthen each check: an instrument maps its whole range monotonically and answers every command it\ndeclares; a tuner gives finite, non-negative gains for the study's models; a hardware plugin\ndescribes joints with limits, opens, reports states, holds goals where it is, and closes."
    )]
    Check(PluginCheckArgs),
    /// Check a plugin library, then copy it (atomically) into the per-user plugin folder as
    /// lib<NAME>.so, where a rig's plugin = "NAME" finds it.
    #[command(
        after_help = "Examples:\n  servoscore plugins install target/release/libmarimba.so\n  servoscore plugins install libmarimba.so --dir /opt/servoscore/plugins\n\nThe folder is --dir, else $XDG_DATA_HOME/servoscore/plugins (default\n~/.local/share/servoscore/plugins); SERVOSCORE_PLUGIN_PATH is searched, never installed into\n(add --dir's folder to it). A library that fails its check is not installed."
    )]
    Install(PluginInstallArgs),
}

#[derive(clap::Args)]
pub struct PluginCheckArgs {
    /// A plugin library file, or a plugin's name (built in, or found in the search path).
    #[arg(value_name = "LIB")]
    pub plugin: String,
    /// A TOML file holding the plugin's configuration table (what a rig's [….config] holds).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct PluginInstallArgs {
    /// The plugin library file to install.
    #[arg(value_name = "LIB")]
    pub library: PathBuf,
    /// The configuration to check it with (as for `plugins check`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The folder to install into; default: the per-user plugin folder.
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
}

/// The kinds `new-plugin` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum NewPluginKind {
    Instrument,
    Tuner,
    Hardware,
}

#[derive(clap::Args)]
pub struct NewPluginArgs {
    /// The plugin's name: what a rig's plugin = "NAME" says, and the crate's name (letters,
    /// digits, `-` and `_`, starting with a letter).
    #[arg(value_name = "NAME")]
    pub name: String,
    /// What kind of plugin.
    #[arg(long, value_enum)]
    pub kind: NewPluginKind,
    /// The folder to write the crate's folder into; default: the current folder.
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// The SDK crate's folder (`plugins/sdk` of a servoscore checkout); default: the one this
    /// servoscore was built from.
    #[arg(long, value_name = "PATH")]
    pub sdk: Option<PathBuf>,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore emulate --rig rigs/sciurus17-dynamixel.toml\n  servoscore play scores/mary.score --rig rigs/sciurus17-dynamixel.toml   (in another terminal)\n  servoscore emulate --rig rigs/sciurus17-dynamixel.toml --fault \"12 overload after_s=3\"\n  servoscore emulate --rig my-rig.toml --bus-file /tmp/bus.toml --status-every 1\n  servoscore emulate --rig rigs/sciurus17-dynamixel.toml --lock-step   (deterministic, for tests)\n  SERVOSCORE_EMULATOR=/tmp/bus.toml servoscore play song.score --rig my-rig.toml\n\nServes the rig's servos ([[hardware.config.joints]]: id, model) on a pseudo-terminal, their\nmotors the simulated arm of [hardware.config.emulator] world (default: the built-in simulated\nrig), its otamatone's sound on the audio socket. A rig with port = \"emulator\" finds it through\nthe bus file (default: $SERVOSCORE_EMULATOR, else $XDG_RUNTIME_DIR/servoscore-emulator.toml).\nCommands on standard input or the control socket: status | fault ID KIND [after_s=S]\n[count=N] [every=N] [delay_ms=MS] | clear ID | click (with --sound-out) | quit. KIND: silent, crc, slow, overload,\noverheat, voltage, electrical-shock, encoder. See docs/hardware.md."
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
    /// Lock-step: the simulated time advances one control period (the rig's rate_hz) per
    /// control cycle of the host (its Sync Write of goals), not with the wall clock, so that
    /// a run is deterministic whatever the machine's load; the plugin then runs as a
    /// simulator (as fast as it can). Without it: real time, with the bus's wire time.
    #[arg(long)]
    pub lock_step: bool,
    /// Also play the otamatone's sound through this output device (`default`, an index or a
    /// name), on the wall clock: a rig with an [audio] input then hears the emulated
    /// instrument through a real audio path (needs --features microphone).
    #[arg(long, value_name = "DEVICE", num_args = 0..=1, default_missing_value = "default")]
    pub sound_out: Option<String>,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore ros2-listen --out track.csv          (on the listening computer)\n  ros2 topic echo /pitch                          (a ROS 2 node hears the track)\n\nThe study's two-computer set-up: the robot's computer plays (servoscore play --rig\nrigs/sim-ros2.toml, or a real robot with an audio_common capture node), this one listens. Each\nestimate is stamped with the ROS time of its frame's centre sample. Needs a build with\n--features ros2. See docs/ros2.md."
)]
pub struct Ros2ListenArgs {
    /// Listen over the range of this rig's instrument (default: the built-in rig's otamatone).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// The DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N")]
    pub domain: Option<u16>,
    /// The robot's namespace (relative topics resolve in it).
    #[arg(long, value_name = "NS", default_value = "/")]
    pub namespace: String,
    /// The sound: audio_common_msgs/msg/AudioDataStamped, with audio_info beside it.
    #[arg(long, value_name = "TOPIC", default_value = "audio_stamped")]
    pub audio_topic: String,
    /// Where the pitch track goes (servoscore_msgs/msg/PitchEstimate).
    #[arg(long, value_name = "TOPIC", default_value = "pitch")]
    pub pitch_topic: String,
    /// One estimate every this many milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 10.0)]
    pub hop_ms: f64,
    /// DDS on the loopback interface only (127.0.0.1).
    #[arg(long)]
    pub loopback: bool,
    /// Stop this many seconds after the first sound (default: at Ctrl-C).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// Also write the track as CSV (ROS time s, Hz, confidence), atomically, when it stops.
    #[arg(long, value_name = "track.csv")]
    pub out: Option<PathBuf>,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore ros2-sim &\n  servoscore play scores/mary.score --rig rigs/sim-ros2.toml\n  servoscore ros2-sim --lock-step --loopback   (deterministic, for tests: rigs/sim-ros2-lockstep.toml)\n  ROS_DOMAIN_ID=7 servoscore ros2-sim --namespace /sciurus17\n\nBehaves towards a client as RT's Sciurus17 bringup does: /<controller>/joint_trajectory\n(trajectory_msgs/JointTrajectory, followed as ros2_control's JointTrajectoryController\nfollows it: interpolated, replaced by a newer one), /joint_states (sensor_msgs/JointState) at\nthe world's rate, the otamatone's sound on /audio_stamped (audio_common_msgs/AudioDataStamped,\nF32LE mono 44.1 kHz, with /audio_info). Runs until Ctrl-C or SIGTERM. Needs a build with\n--features ros2. See docs/ros2.md."
)]
pub struct Ros2SimArgs {
    /// The simulated world: a `sim` rig whose [hardware.config] to serve (default: the built-in
    /// simulated rig).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
    /// One simulated period per trajectory received, on a simulated clock from 0 (a client
    /// with lock_step = true), instead of the wall clock.
    #[arg(long)]
    pub lock_step: bool,
    /// The DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N")]
    pub domain: Option<u16>,
    /// The robot's namespace.
    #[arg(long, value_name = "NS", default_value = "/")]
    pub namespace: String,
    /// The JointTrajectoryController's name.
    #[arg(long, value_name = "NAME", default_value = "left_arm_controller")]
    pub controller: String,
    /// DDS on the loopback interface only (127.0.0.1): nothing leaves this machine.
    #[arg(long)]
    pub loopback: bool,
    /// Also publish /clock (the simulated time with --lock-step).
    #[arg(long)]
    pub clock: bool,
    /// The simulator's noise seed (overrides the world's).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Serve the controller loaded but not active: it rejects goals and ignores its topic (as
    /// `ros2 control set_controller_state left_arm_controller inactive` leaves it).
    #[arg(long)]
    pub inactive: bool,
    /// Deactivate the controller this many seconds after its first command: the running goal
    /// is aborted and nothing is taken afterwards (someone switched it off mid-piece).
    #[arg(long, value_name = "S")]
    pub deactivate_after: Option<f64>,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore import song.mid -o song.score\n  servoscore import song.mid --track 3 --channel 2 --priority last\n  servoscore import tunes.abc --list\n  servoscore import tunes.abc --tune 12 -o tune12.score\n  servoscore play tunes.abc --tune 'Drowsy Maggie'\n  servoscore import chorale.musicxml --list\n  servoscore import chorale.mxl --part Soprano -o soprano.score\n  servoscore play sonata.musicxml --part 1 --staff 1\n  servoscore import song.mid --transpose auto | less\n  servoscore play song.mid\n\nWithout -o the score is printed. The melody is chosen from the parts (a channel of a track):\ntrack names like melody, lead, vocal or solo, a higher mean pitch, less polyphony and more notes\ncount for a part; channel 10 (drums) is left out unless named. The parts, and what the skyline\ndropped or shortened, are in the score's header comment. Repairs of a damaged file are printed\nas warnings naming the track, the byte offset and the time. See docs/midi.md.\n\nAn ABC file's tune, or a MusicXML file's part (one voice, one staff or every staff of it), keeps\nits structure: repeats and endings stay repeats, key, metre and tempo changes, ties, tuplets,\ngrace notes, slurs, decorations and navigation marks are written in the score's language;\nchords keep their top note (--priority lowest or last: another); what could not be kept is counted in the header comment. See\ndocs/import.md."
)]
pub struct ImportArgs {
    /// The MIDI file (a Standard MIDI File, .mid, .midi, .kar, or RIFF .rmi), ABC file (one or
    /// many tunes) or MusicXML file (.musicxml, .xml, or compressed .mxl); told by its content.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// ABC: list the file's tunes (X: number, title, line); MusicXML: its parts (place, id,
    /// notes, name). Imports none.
    #[arg(long)]
    pub list: bool,
    /// Write the score here (atomically) instead of to standard output.
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    pub output: Option<PathBuf>,
    #[command(flatten)]
    pub midi: MidiArgs,
    /// Move the melody: `auto` (by octaves into the instrument's range) or a number of semitones.
    #[arg(long, value_name = "auto|N", allow_hyphen_values = true, value_parser = parse_transpose)]
    pub transpose: Option<Transpose>,
    /// The rig whose instrument's range the melody is fitted to (default: the built-in rig's
    /// otamatone).
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
}

#[derive(Clone, Copy, Default, ValueEnum)]
pub enum PriorityArg {
    /// The highest note (the melody on top).
    #[default]
    Highest,
    /// The lowest note (a bass line).
    Lowest,
    /// The newest note.
    Last,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore export scores/mary.score -o mary.mid\n  servoscore export scores/otamatone-showcase.score\n  servoscore export song.mid -o cleaned.mid\n\nA type-1 file: a conductor track (title, the score's starting tempo, meter and key) and the\nmelody on channel 1 with its velocities, each note as long as it is pressed, cents and slides\nas pitch bend (its range set by RPN 0). Default output: the score's path with .mid. Importing\nthe file gives back the same notes. See docs/midi.md."
)]
pub struct ExportArgs {
    /// The score file (or a MIDI file, which is imported first).
    #[arg(value_name = "SCORE")]
    pub file: PathBuf,
    /// Where to write the MIDI file (atomically); default the score's path with .mid.
    #[arg(short = 'o', long = "output", value_name = "OUT.mid")]
    pub output: Option<PathBuf>,
    #[command(flatten)]
    pub midi: MidiArgs,
}

/// `--feedforward on|off`.
pub fn on_off(text: &str) -> Result<bool, String> {
    match text {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("'{text}': give on or off")),
    }
}

/// `--transpose auto|N` (compiling and importing alike).
pub fn parse_transpose(text: &str) -> Result<Transpose, String> {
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
