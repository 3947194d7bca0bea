//! The `servoscore` command line: the logger, parsing, dispatch to one module per command
//! (`commands`), the exit code and the error printing. The arguments are in `args`, what the
//! commands share in `common`.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

// The binary's printing macros, in place of the standard ones (which panic on a closed pipe):
// defined before the modules, they are the ones every module below uses. See `pipes`.
macro_rules! println {
    () => { $crate::pipes::out(format_args!(""), true) };
    ($($arg:tt)*) => { $crate::pipes::out(format_args!($($arg)*), true) };
}
macro_rules! print {
    ($($arg:tt)*) => { $crate::pipes::out(format_args!($($arg)*), false) };
}
macro_rules! eprintln {
    () => { $crate::pipes::err(format_args!(""), true) };
    ($($arg:tt)*) => { $crate::pipes::err(format_args!($($arg)*), true) };
}

mod args;
mod commands;
mod common;
mod midi;
mod notation;
mod pipes;

use args::{Cli, Command};

/// The engine's log on standard error; `SERVOSCORE_LOG=error|warn|info|debug|trace` sets how
/// much (default `warn`). Plugins' log lines arrive here too, under `plugin`. The DDS stack's
/// own lines (RustDDS, ros2-client: discovery chatter, shutdown noise) only at `debug` and
/// beyond: what goes wrong with ROS 2 reaches the user as the plugin's own errors.
struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, metadata: &log::Metadata<'_>) -> bool {
        let dds = metadata.target().starts_with("rustdds")
            || metadata.target().starts_with("ros2_client");
        metadata.level() <= log::max_level()
            && (!dds || log::max_level() >= log::LevelFilter::Debug)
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

/// Keeps the heap's freed memory for the next allocation instead of handing each large block
/// back to the kernel. glibc serves every block of 128 KiB or more with its own mmap and
/// unmaps it on free, so a score's stages (the parser's token queue, the syntax tree, the
/// notes, the keyframes) each fault in fresh zeroed pages where the stage before freed as many:
/// a third of `check`'s page faults on 10,000 notes (2,115 → 1,448). Blocks from 32 MiB still
/// get their own mapping, so a million-note compile's largest buffers are returned as before.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory_for_reuse() {
    const THRESHOLD: libc::c_int = 32 << 20;
    // SAFETY: mallopt only sets allocator parameters; it is called before any other thread
    // exists. A refusal (0) leaves glibc's defaults, which are correct, only slower.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, THRESHOLD);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory_for_reuse() {}

fn main() -> ExitCode {
    keep_freed_memory_for_reuse();
    init_log();
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(1)
        }
    }
}

fn run(command: Command) -> Result<ExitCode> {
    use commands::*;
    match command {
        Command::Check(args) => check::run(args),
        Command::Compile(args) => compile::run(args),
        Command::Play(args) => play::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Identify(args) => identify::run(args),
        Command::Compare(args) => compare::run(args),
        Command::Emulate(args) => emulate::run(args),
        Command::Import(args) => import::run(args),
        Command::Export(args) => export::run(args),
        Command::Tune(args) => tune::run(args),
        Command::Pitch(args) => pitch::run(args),
        Command::Plugins(args) => plugins::run(args),
        Command::NewPlugin(args) => new_plugin::run(args),
        Command::Devices => devices::run(),
        Command::Listen(args) => listen::run(args),
        Command::Roundtrip(args) => roundtrip::run(args),
        Command::Ros2Sim(args) => ros2_sim::run(args),
        Command::Ros2Listen(args) => ros2_sim::listen(args),
    }
}
