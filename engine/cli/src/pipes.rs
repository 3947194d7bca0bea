//! Standard output and standard error when either may be a closed pipe.
//!
//! `servoscore check x.score 2>&1 | head -1` closes the pipe after one line; the standard
//! printing macros then panic ("failed printing to stderr", exit status 101). The binary's own
//! `println!`, `print!` and `eprintln!` (in `main.rs`) come here instead: a stream
//! that turns out closed is not written again, and the command goes quietly on to its end and
//! its usual exit status. It does not stop there and then: a robot run must still reach its
//! safe stop, and a check its verdict.

use std::fmt;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
static STDERR_CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes `args` (and a line end with `newline`) to standard output.
pub fn out(args: fmt::Arguments<'_>, newline: bool) {
    if let Err(e) = write(std::io::stdout().lock(), &STDOUT_CLOSED, args, newline)
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        // Output that cannot be written (a full disk) is worth a word where there is one.
        err(
            format_args!("error: cannot write to standard output: {e}"),
            true,
        );
    }
}

/// Writes `args` (and a line end with `newline`) to standard error.
pub fn err(args: fmt::Arguments<'_>, newline: bool) {
    // Nothing is left to tell of an error on standard error itself.
    let _ = write(std::io::stderr().lock(), &STDERR_CLOSED, args, newline);
}

fn write(
    mut stream: impl Write,
    closed: &AtomicBool,
    args: fmt::Arguments<'_>,
    newline: bool,
) -> std::io::Result<()> {
    if closed.load(Ordering::Relaxed) {
        return Ok(());
    }
    // One write per line, so that lines from two threads do not interleave.
    let mut text = args.to_string();
    if newline {
        text.push('\n');
    }
    let result = stream
        .write_all(text.as_bytes())
        .and_then(|()| stream.flush());
    if result.is_err() {
        closed.store(true, Ordering::Relaxed);
    }
    result
}
