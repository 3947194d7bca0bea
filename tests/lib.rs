//! End-to-end tests live in `tests/*.rs`; this library holds shared helpers that need nothing
//! but the standard library (and serde_json, to read cargo's messages): where the workspace, the
//! example scores and the `servoscore` binary are, building the plugin libraries, and the reader
//! of the `%!` annotations of the diagnostics suite.

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding `engine/`, `scores/`, `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent folder")
        .to_path_buf()
}

/// Every `*.score` file directly in `dir`, sorted by name.
pub fn score_files_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "score"))
        .collect();
    files.sort();
    files
}

/// The example scores in `scores/`, globbed now (the folder grows while we test).
pub fn example_scores() -> Vec<PathBuf> {
    score_files_in(&workspace_root().join("scores"))
}

/// The `servoscore` binary built beside the running test executable
/// (`target/<profile>/servoscore`; the test itself is in `target/<profile>/deps/`).
///
/// Panics with instructions when it has not been built: `cargo test -p servoscore-tests` alone
/// does not build the engine's binary; `cargo test --workspace` does (cargo builds a package's
/// binaries for its integration tests, and `engine/tests/binary.rs` is one).
pub fn servoscore_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable's path");
    let deps = exe.parent().expect("the test executable's folder");
    let profile_dir = deps.parent().expect("target/<profile>");
    let name = format!("servoscore{}", std::env::consts::EXE_SUFFIX);
    let bin = profile_dir.join(&name);
    assert!(
        bin.is_file(),
        "the servoscore binary is missing at {}: run `cargo test --workspace` (or `cargo build -p \
         servoscore` first) so that the CLI is built next to the tests",
        bin.display()
    );
    bin
}

/// Runs the `servoscore` binary with `args` in `dir`.
pub fn run_in(dir: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(servoscore_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run servoscore")
}

/// (name, onset s, duration s) of every note `servoscore compile ARGS --format json` gives, run
/// in `dir`.
pub fn compiled_notes(dir: &Path, args: &[&str]) -> Vec<(String, f64, f64)> {
    let mut all = vec!["compile"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--format", "json"]);
    let o = run_in(dir, &all);
    assert_exit(&o, 0);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).expect("compile's JSON");
    json["notes"]
        .as_array()
        .expect("its notes")
        .iter()
        .map(|n| {
            (
                n["name"].as_str().unwrap_or_default().to_string(),
                n["start_s"].as_f64().unwrap_or(f64::NAN),
                n["duration_s"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// Asserts that `notes` ([`compiled_notes`]) are `want`: names in order, onsets within 1 µs.
#[track_caller]
pub fn assert_onsets(notes: &[(String, f64, f64)], want: &[(&str, f64)]) {
    let got: Vec<(&str, f64)> = notes.iter().map(|(n, s, _)| (n.as_str(), *s)).collect();
    assert_eq!(got.len(), want.len(), "{got:?}\nwant {want:?}");
    for ((gn, gs), (wn, ws)) in got.iter().zip(want) {
        assert!(gn == wn && (gs - ws).abs() < 1e-6, "{got:?}\nwant {want:?}");
    }
}

/// Output bytes as text (lossy).
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Asserts that the command exited with `code` and did not panic, showing its output if not.
#[track_caller]
pub fn assert_exit(o: &std::process::Output, code: i32) {
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(code),
        "exit status {:?}\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        o.status,
    );
    assert!(
        !stderr.contains("panicked"),
        "the binary panicked:\n{stderr}"
    );
}

/// A child process whose stdout and stderr are read as it runs (a chatty child, a run that
/// warns every cycle, must never block on a full pipe while the test waits for something
/// else).
pub struct PipedChild {
    child: std::process::Child,
    stdout: std::thread::JoinHandle<Vec<u8>>,
    stderr: std::thread::JoinHandle<Vec<u8>>,
}

impl PipedChild {
    /// Starts `command` with its stdout and stderr piped and read.
    pub fn spawn(command: &mut std::process::Command) -> PipedChild {
        use std::io::Read;
        fn drain(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
            std::thread::spawn(move || {
                let mut bytes = Vec::new();
                if let Some(mut pipe) = pipe {
                    let _ = pipe.read_to_end(&mut bytes);
                }
                bytes
            })
        }
        let mut child = command
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start the child");
        let (stdout, stderr) = (drain(child.stdout.take()), drain(child.stderr.take()));
        PipedChild {
            child,
            stdout,
            stderr,
        }
    }

    /// Whether it has ended.
    pub fn has_exited(&mut self) -> bool {
        self.child.try_wait().expect("the child's status").is_some()
    }

    /// Waits for it at most `limit`; `Err` with what it wrote when it had to be killed: a run
    /// that hangs fails its test instead of holding up the whole suite.
    pub fn output_within(
        mut self,
        limit: std::time::Duration,
    ) -> Result<std::process::Output, std::process::Output> {
        let started = std::time::Instant::now();
        let (status, in_time) = loop {
            if let Some(status) = self.child.try_wait().expect("the child's status") {
                break (status, true);
            }
            if started.elapsed() > limit {
                let _ = self.child.kill();
                break (self.child.wait().expect("the killed child's status"), false);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let output = std::process::Output {
            status,
            stdout: self.stdout.join().unwrap_or_default(),
            stderr: self.stderr.join().unwrap_or_default(),
        };
        if in_time { Ok(output) } else { Err(output) }
    }
}

/// A small deterministic generator (xorshift), so that a fuzzing test's failure is reproduced
/// by its seed.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// A number below `n` (which must not be 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// How bad an expected diagnostic is (the words used in annotations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    Warning,
    Error,
}

impl Level {
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Warning => "warning",
            Level::Error => "error",
        }
    }
}

/// One diagnostic a test file expects, read from an annotation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Expected {
    pub level: Level,
    /// 1-based line and column (in characters) of the start of the diagnostic's span.
    pub line: usize,
    pub col: usize,
    /// A substring of the message.
    pub message: String,
    /// Substrings that must each occur in one of the diagnostic's help lines.
    pub help: Vec<String>,
    /// The line of the annotation itself, for messages.
    pub annotation_line: usize,
}

/// Options for compiling an annotated file, from its directives.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Directives {
    /// `%! transpose: auto` or `%! transpose: -12`.
    pub transpose: Option<String>,
    /// `%! strict`.
    pub strict: bool,
}

/// The annotations of a diagnostics test file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Annotations {
    pub expected: Vec<Expected>,
    pub directives: Directives,
}

/// Whether a line is an annotation line: after optional spaces, `%!` (a comment of the score
/// language) or `#!` (a TOML comment, for annotations inside the front matter).
fn annotation_body(line: &str) -> Option<&str> {
    let t = line.trim_start();
    t.strip_prefix("%!").or_else(|| t.strip_prefix("#!"))
}

/// Reads the annotations of a diagnostics test file.
///
/// ```text
/// %! error 7: expected a duration        the diagnostic starts at column 7 of the next
/// %! help: note values are 1 2 4         non-annotation line; `help:` lines add help
/// o4 c4 dx e                             substrings to the annotation above them
/// %! warning 3:12: this bar has          an explicit line:column (for places no annotation
///                                        can be put above, like line 1 of a front matter)
/// #! error 8: front matter tempo         `#!` instead of `%!` inside the TOML front matter
/// %! transpose: auto                     compile with --transpose auto (or a number)
/// %! strict                              compile with --strict
/// ```
///
/// Columns count characters, as the engine's `line:col` does. Panics on a malformed
/// annotation, naming its line.
pub fn parse_annotations(text: &str) -> Annotations {
    let lines: Vec<&str> = text.split('\n').collect();
    let mut out = Annotations::default();
    for (i, raw) in lines.iter().enumerate() {
        let Some(body) = annotation_body(raw) else {
            continue;
        };
        let annotation_line = i + 1;
        let body = body.trim();
        if body == "strict" {
            out.directives.strict = true;
            continue;
        }
        if let Some(t) = body.strip_prefix("transpose:") {
            out.directives.transpose = Some(t.trim().to_string());
            continue;
        }
        if let Some(h) = body.strip_prefix("help:") {
            let last = out.expected.last_mut().unwrap_or_else(|| {
                panic!("line {annotation_line}: `help:` must follow an error or warning annotation")
            });
            last.help.push(h.trim().to_string());
            continue;
        }
        let (level, rest) = if let Some(r) = body.strip_prefix("error ") {
            (Level::Error, r)
        } else if let Some(r) = body.strip_prefix("warning ") {
            (Level::Warning, r)
        } else {
            panic!("line {annotation_line}: unknown annotation {body:?}");
        };
        let (position, message) = rest.split_once(": ").unwrap_or_else(|| {
            panic!("line {annotation_line}: expected `error COL: message`, found {body:?}")
        });
        let number = |s: &str| -> usize {
            s.trim().parse().unwrap_or_else(|_| {
                panic!("line {annotation_line}: {s:?} is not a line or column number")
            })
        };
        let (line, col) = match position.split_once(':') {
            Some((l, c)) => (number(l), number(c)),
            None => {
                // The next line that is not an annotation.
                let target = (i + 1..lines.len())
                    .find(|&j| annotation_body(lines[j]).is_none())
                    .unwrap_or_else(|| {
                        panic!("line {annotation_line}: no line below this annotation")
                    });
                (target + 1, number(position))
            }
        };
        out.expected.push(Expected {
            level,
            line,
            col,
            message: message.trim().to_string(),
            help: Vec::new(),
            annotation_line,
        });
    }
    out
}

/// The target folder and profile folder name the running test executable was built into
/// (`target/<profile>/deps/<test>` → (`target`, `<profile>`)).
fn test_target_dir() -> (PathBuf, String) {
    let exe = std::env::current_exe().expect("the test executable's path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test executable is in target/<profile>/deps/");
    let profile = profile_dir
        .file_name()
        .expect("target/<profile>")
        .to_string_lossy()
        .into_owned();
    let target = profile_dir
        .parent()
        .expect("target/<profile> has a parent folder")
        .to_path_buf();
    (target, profile)
}

/// A folder of this test build's target folder (`target/<name>`), created if need be: for
/// builds the tests make themselves (a plugin crate outside the workspace), kept between runs so
/// that their dependencies are compiled once.
pub fn target_subdir(name: &str) -> PathBuf {
    let (target, _) = test_target_dir();
    let dir = target.join(name);
    std::fs::create_dir_all(&dir)
        .unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    dir
}

/// The arguments made safe for a file name: runs of characters other than ASCII letters and digits
/// become one `-` (`-C panic=abort` → `C-panic-abort`).
fn file_name_tag(args: &[&str]) -> String {
    let joined = args.join(" ");
    let mut tag = String::new();
    for c in joined.chars() {
        if c.is_ascii_alphanumeric() {
            tag.push(c);
        } else if !tag.is_empty() && !tag.ends_with('-') {
            tag.push('-');
        }
    }
    tag.trim_end_matches('-').to_string()
}

/// Runs cargo with `args` in `dir`, a crate outside this workspace (a plugin scaffold, the MIDI
/// example), building into `target`: offline when the registry cache has every dependency (CI
/// has no network), else online. Panics with cargo's output when it fails.
pub fn cargo_in(dir: &Path, target: &Path, args: &[&str]) {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let run = |offline: bool| {
        let mut command = std::process::Command::new(&cargo);
        command
            .args(args)
            .current_dir(dir)
            .env("CARGO_TARGET_DIR", target)
            // What the outer `cargo test` set is for the workspace, not for this crate.
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS");
        if offline {
            command.arg("--offline");
        }
        command.output().expect("cargo runs")
    };
    let mut o = run(true);
    if !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("offline") {
        o = run(false);
    }
    assert!(
        o.status.success(),
        "cargo {args:?} in {} failed:\n{}",
        dir.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// What [`build_plugin`] was asked to build: the package and its extra rustc arguments.
type BuildRequest = (String, Vec<String>);

/// The builds [`build_plugin`] has done in this process, and the library each gave.
static BUILT: std::sync::Mutex<Vec<(BuildRequest, PathBuf)>> = std::sync::Mutex::new(Vec::new());

/// Builds the workspace package `package` (a plugin `cdylib`) with the running test's profile
/// (`debug`, or `release` when the test itself was built with `--release`) and returns the path
/// of the library file (`target/<profile>/libservoscore_test_plugin_panicky.so` on Linux).
///
/// * Without `extra_rustc_args` it runs `$CARGO build -p <package>`.
/// * With them (`&["-C", "panic=abort"]`) it runs `$CARGO rustc -p <package> --lib -- <args>`
///   in a separate target folder (`target/plugin-variants/`, so the variant never replaces the
///   normal build), then copies the library to its own name beside the normal one
///   (`libservoscore_test_plugin_abort-C-panic-abort.so`), so that no later build changes what a
///   test loads. The copy replaces an older one by renaming (a new file, never an overwrite of
///   a library some process may have mapped).
///
/// `$CARGO` is the cargo running the tests (fallback `cargo`). Builds are serialised by a
/// process-wide lock (cargo's own lock on the target folder serialises test processes) and
/// remembered: the same package and arguments are built once per process. Panics with cargo's
/// output when the build fails.
pub fn build_plugin(package: &str, extra_rustc_args: &[&str]) -> PathBuf {
    let key: BuildRequest = (
        package.to_string(),
        extra_rustc_args
            .iter()
            .map(|a| a.to_string())
            .collect::<Vec<_>>(),
    );
    // A panicking test that held the lock leaves nothing half-done behind it: keep going.
    let mut built = BUILT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((_, path)) = built.iter().find(|(k, _)| *k == key) {
        return path.clone();
    }

    let (target, profile) = test_target_dir();
    let target = if extra_rustc_args.is_empty() {
        target
    } else {
        target.join("plugin-variants")
    };
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut command = std::process::Command::new(&cargo);
    command.current_dir(workspace_root());
    if extra_rustc_args.is_empty() {
        command.args(["build", "-p", package]);
    } else {
        command.args(["rustc", "-p", package, "--lib"]);
    }
    // The messages name the library file: a package's lib name need not be its own name
    // (the example xylophone's library is libxylophone.so).
    command.arg("--message-format=json-render-diagnostics");
    command.arg("--target-dir").arg(&target);
    match profile.as_str() {
        "debug" => {}
        "release" => {
            command.arg("--release");
        }
        other => {
            command.args(["--profile", other]);
        }
    }
    if !extra_rustc_args.is_empty() {
        command.arg("--").args(extra_rustc_args);
    }
    let output = command
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", cargo.to_string_lossy()));
    assert!(
        output.status.success(),
        "building {package} failed ({:?}):\n{}",
        command,
        String::from_utf8_lossy(&output.stderr)
    );

    let library = built_library(&output.stdout).unwrap_or_else(|| {
        panic!(
            "cargo built {package} but named no library file: is it a cdylib?\n{}",
            String::from_utf8_lossy(&output.stdout)
        )
    });
    assert!(
        library.is_file(),
        "cargo built {package} but {} is missing",
        library.display()
    );
    let library = if extra_rustc_args.is_empty() {
        library
    } else {
        let (normal_target, _) = test_target_dir();
        let stem = library
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(std::env::consts::DLL_SUFFIX))
            .expect("a library file name");
        let copy = normal_target.join(&profile).join(format!(
            "{stem}-{}{}",
            file_name_tag(extra_rustc_args),
            std::env::consts::DLL_SUFFIX
        ));
        let partial = copy.with_extension(format!("partial-{}", std::process::id()));
        std::fs::copy(&library, &partial).unwrap_or_else(|e| {
            panic!(
                "cannot copy {} to {}: {e}",
                library.display(),
                partial.display()
            )
        });
        std::fs::rename(&partial, &copy).unwrap_or_else(|e| {
            panic!(
                "cannot rename {} to {}: {e}",
                partial.display(),
                copy.display()
            )
        });
        copy
    };
    built.push((key, library.clone()));
    library
}

/// The dynamic library cargo's JSON messages (`--message-format=json`) say it built: the last
/// `cdylib` artifact's file with the platform's library suffix (the package asked for is built
/// after its dependencies).
fn built_library(messages: &[u8]) -> Option<PathBuf> {
    String::from_utf8_lossy(messages)
        .lines()
        // From the end: the last artifact is the package asked for.
        .rev()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .filter(|m| m["reason"] == "compiler-artifact")
        .filter(|m| {
            m["target"]["kind"]
                .as_array()
                .is_some_and(|kinds| kinds.iter().any(|k| k == "cdylib"))
        })
        .filter_map(|m| {
            m["filenames"].as_array()?.iter().find_map(|f| {
                f.as_str()
                    .filter(|f| f.ends_with(std::env::consts::DLL_SUFFIX))
                    .map(PathBuf::from)
            })
        })
        .next()
}

/// A running `servoscore emulate` (the tests of the emulated bus start their own, on a bus file
/// in their temporary folder), killed when dropped.
pub struct Emulator {
    child: std::process::Child,
    bus_file: PathBuf,
}

impl Emulator {
    /// Starts the emulator for the rig file `rig` with its bus file in `dir` and `extra`
    /// arguments (`--lock-step`, `--fault …`), and waits until it is ready.
    pub fn start(dir: &Path, rig: impl AsRef<std::ffi::OsStr>, extra: &[&str]) -> Emulator {
        use std::process::{Command, Stdio};
        let bus_file = dir.join("bus.toml");
        let child = Command::new(servoscore_bin())
            .arg("emulate")
            .arg("--rig")
            .arg(rig)
            .arg("--bus-file")
            .arg(&bus_file)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start servoscore emulate");
        let emulator = Emulator { child, bus_file };
        // Generous: a loaded machine may take a while to start a process.
        let started = std::time::Instant::now();
        while !emulator.bus_file.exists() {
            assert!(
                started.elapsed() < std::time::Duration::from_secs(60),
                "the emulator wrote no bus file"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        emulator
    }

    /// The bus file it announced itself in.
    pub fn bus_file(&self) -> &Path {
        &self.bus_file
    }

    /// One command on the control socket, and its answer.
    pub fn command(&self, line: &str) -> String {
        use std::io::{BufRead, Write};
        let socket = PathBuf::from(format!("{}.control", self.bus_file.display()));
        let mut stream =
            std::os::unix::net::UnixStream::connect(&socket).expect("the control socket");
        stream
            .set_read_timeout(Some(std::time::Duration::from_secs(30)))
            .unwrap();
        writeln!(stream, "{line}").unwrap();
        let mut answer = String::new();
        std::io::BufReader::new(stream)
            .read_line(&mut answer)
            .unwrap();
        answer.trim_end().to_string()
    }

    /// `servoscore` with this emulator's bus file in the environment, run in `dir`.
    pub fn servoscore(&self, dir: &Path) -> std::process::Command {
        let mut command = std::process::Command::new(servoscore_bin());
        command
            .current_dir(dir)
            .env("SERVOSCORE_EMULATOR", &self.bus_file);
        command
    }

    /// Kills it now (a test of what a dead bus does).
    pub fn kill(&mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_relative_absolute_help_and_directives() {
        let text = "%! strict\n%! transpose: auto\n%! error 4: first\n%! help: do this\n\
                    %! warning 2:7: second\nc4 dx\n#! error 1: third\nx\n";
        let a = parse_annotations(text);
        assert!(a.directives.strict);
        assert_eq!(a.directives.transpose.as_deref(), Some("auto"));
        assert_eq!(a.expected.len(), 3);
        assert_eq!(
            (a.expected[0].level, a.expected[0].line, a.expected[0].col),
            (Level::Error, 6, 4)
        );
        assert_eq!(a.expected[0].help, vec!["do this".to_string()]);
        assert_eq!(a.expected[0].message, "first");
        assert_eq!(
            (a.expected[1].level, a.expected[1].line, a.expected[1].col),
            (Level::Warning, 2, 7)
        );
        assert_eq!((a.expected[2].line, a.expected[2].col), (8, 1));
    }

    #[test]
    fn variant_file_names_keep_letters_and_digits() {
        assert_eq!(file_name_tag(&["-C", "panic=abort"]), "C-panic-abort");
        assert_eq!(file_name_tag(&["--cfg", "feature=\"x\""]), "cfg-feature-x");
    }
}
