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

/// Lets a batch command's heap come in transparent huge pages (2 MiB) where the kernel gives
/// them on request (`madvise` mode, a common default). Every fresh 4 KiB page costs a fault
/// and a zeroing: on the 2-core VM this project is measured on, touching 6 MiB took 6.2 ms in
/// small pages and 1.3 ms in huge ones, and `check` of 10,000 notes spent a third of its time
/// in the kernel on 1,363 faults (275 with this; 10.7 → 8.1 ms whole process). The heap is
/// grown once by 64 MiB of address space (not memory: pages come when touched) and that range
/// is marked; what the heap grows beyond it stays in small pages. Not for the commands that
/// drive a robot: a huge-page fault may compact memory first, a pause a control loop must not
/// take.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn heap_in_huge_pages() {
    const HUGE: usize = 2 << 20;
    const RESERVE: usize = 64 << 20;
    const PROBE: usize = 16 << 20;
    // SAFETY: mallopt, malloc, free, sbrk(0) (which only reads the break) and madvise on
    // memory the allocator owns but has not handed out: MADV_HUGEPAGE changes how its pages
    // are backed, never their contents. Any refusal leaves small pages, which are correct.
    unsafe {
        // The heap keeps RESERVE of free space past its top whenever it grows (and trims
        // only beyond it, M_TRIM_THRESHOLD being smaller), so the range marked stays mapped.
        if libc::mallopt(libc::M_TOP_PAD, RESERVE as libc::c_int) == 0 {
            return;
        }
        // A block larger than the heap's free space makes it grow now. Growing, the heap
        // writes its new end's header past the block, before the range can be marked: that
        // one page keeps its 2 MiB in small pages, so the block is made large enough (below
        // M_MMAP_THRESHOLD, or it would be mapped on its own) to put it past what most
        // scores use.
        let probe = libc::malloc(PROBE);
        if probe.is_null() {
            return;
        }
        libc::free(probe);
        // (Freeing it may have trimmed the heap's end back to the reserve.)
        let start = (probe as usize).next_multiple_of(HUGE);
        let end = libc::sbrk(0) as usize;
        // Only where the block came from the heap's end (brk), as it does in the main arena.
        let from_heap = (probe as usize) < end && end - (probe as usize) <= RESERVE + PROBE + HUGE;
        if from_heap && end > start + HUGE {
            let len = (end - start) / HUGE * HUGE;
            if libc::madvise(start as *mut libc::c_void, len, libc::MADV_HUGEPAGE) == 0 {
                // The heap hands out its free end from the bottom: a block kept to the end of
                // the process fills the small pages below the marked range (up to 2 MiB of
                // address space, one page of it touched), so what comes next starts in it.
                let below = start - probe as usize;
                if below > 64 {
                    // (black_box: an allocation never used may otherwise be optimised away.)
                    std::hint::black_box(libc::malloc(below - 32));
                }
            }
        }
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn heap_in_huge_pages() {}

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
    if matches!(
        command,
        Command::Check(_) | Command::Compile(_) | Command::Import(_) | Command::Export(_)
    ) {
        heap_in_huge_pages();
    }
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
