//! The example hardware plugin that is not an arm (plugins/examples/midi-out, `midiout`),
//! built as a `cdylib` with its JACK backend, checked and loaded by path, installed and found by
//! name: a score played through it comes out as MIDI on a real MIDI port, received by an
//! independent client.
//!
//! The MIDI system is a JACK server (`jackd`, Debian's jackd2) with its dummy driver, started by
//! each test under a name of its own, so no sound card, kernel module or other test is involved:
//! this machine has no ALSA sequencer (/dev/snd/seq) for ALSA's virtual MIDI client. The receiver
//! is JACK's own `jack_midi_dump`, which prints each event with its frame time. `.ci/run`
//! installs both. They run with the tests crate's feature `midi`:
//! `cargo test -p servoscore-tests --features midi --test midi_out`.

use servoscore_tests::{
    assert_exit, cargo_in, servoscore_bin, target_subdir, text, workspace_root,
};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The example built with its JACK backend (once per test process; cargo's lock on the target
/// folder serialises it with other test processes). It is a workspace of its own
/// (plugins/examples/midi-out/Cargo.toml says why), built into a target folder of its own.
fn midi_out_library() -> &'static Path {
    static LIBRARY: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    LIBRARY.get_or_init(|| {
        let target = target_subdir("midi-out-target");
        cargo_in(
            &workspace_root().join("plugins/examples/midi-out"),
            &target,
            &["build", "--features", "jack"],
        );
        let library = target.join("debug").join(format!(
            "{}midiout{}",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        ));
        assert!(library.is_file(), "no {}", library.display());
        library
    })
}

/// The dummy driver's sample rate: frame times divide by it.
const JACK_RATE_HZ: f64 = 48_000.0;

/// A JACK server of this test's own, stopped when dropped. One at a time in this process: JACK's
/// servers share one registry in /dev/shm, and on a loaded machine a client of one server
/// sometimes failed to open while another server started or stopped.
struct Jack {
    name: String,
    server: Child,
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

static ONE_SERVER: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Fails with what to install unless the JACK server and the clients these tests run are here.
fn require_jack() {
    for tool in ["jackd", "jack_wait", "jack_lsp", "jack_midi_dump"] {
        let found = std::env::var_os("PATH")
            .is_some_and(|path| std::env::split_paths(&path).any(|d| d.join(tool).is_file()));
        assert!(
            found,
            "`{tool}` is not installed: these tests need a JACK server and its example clients \
             (Debian: apt-get install jackd2 libjack-jackd2-dev; .ci/run installs them)"
        );
    }
}

impl Jack {
    /// Starts `jackd` with the dummy driver under a name of this test's own, and waits until a
    /// client can connect (`jack_wait -c` fails until the server has made its socket).
    fn start(tag: &str, dir: &Path) -> Jack {
        let name = format!("servoscore-{tag}-{}", std::process::id());
        let log = dir.join("jackd.log");
        let log_file = std::fs::File::create(&log).unwrap();
        require_jack();
        // A test that failed while it held the lock left nothing running: go on.
        let one_at_a_time = ONE_SERVER
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let server = Command::new("jackd")
            .args([
                "-n",
                &name,
                "--no-realtime",
                "-d",
                "dummy",
                "-r",
                "48000",
                "-p",
                "256",
            ])
            .env("JACK_NO_AUDIO_RESERVATION", "1")
            .stdout(Stdio::from(log_file.try_clone().unwrap()))
            .stderr(Stdio::from(log_file))
            .spawn()
            .expect("start jackd");
        let mut jack = Jack {
            name,
            server,
            _one_at_a_time: one_at_a_time,
        };
        let start = Instant::now();
        loop {
            let check = jack
                .client("jack_wait")
                .args(["-s", &jack.name, "-c"])
                .output()
                .expect("run jack_wait");
            if check.status.success() && text(&check.stdout).trim() == "running" {
                return jack;
            }
            let exited = jack.server.try_wait().expect("jackd's status");
            assert!(
                exited.is_none() && start.elapsed() < Duration::from_secs(60),
                "the JACK server {} did not start ({}): {}",
                jack.name,
                exited.map_or("still not up after a minute".to_string(), |s| s.to_string()),
                std::fs::read_to_string(&log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A command that talks to this server, and never starts one of its own (a JACK client
    /// that finds no server starts the default one unless told not to).
    fn client(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut command = Command::new(program);
        command
            .env("JACK_DEFAULT_SERVER", &self.name)
            .env("JACK_NO_START_SERVER", "1");
        command
    }

    /// The server's ports now, one a line.
    fn ports(&self) -> String {
        let ports = self
            .client("jack_lsp")
            .arg("-s")
            .arg(&self.name)
            .output()
            .expect("run jack_lsp");
        text(&ports.stdout)
    }
}

/// Stops a JACK process as a person would, with SIGTERM, so that it takes itself out of JACK's
/// shared registry (a server killed outright stays there, and JACK refuses a ninth); SIGKILL
/// only if it has not gone in ten seconds.
fn terminate(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

impl Drop for Jack {
    fn drop(&mut self) {
        terminate(&mut self.server);
    }
}

/// `jack_midi_dump` as client `listener`, printing into a file, stopped when dropped.
struct Listener {
    child: Child,
    log: PathBuf,
}

impl Listener {
    fn start(jack: &Jack, dir: &Path) -> Listener {
        let log = dir.join("midi-dump.txt");
        let errors = dir.join("midi-dump.err");
        let mut child = jack
            .client("jack_midi_dump")
            .args(["-a", "listener"])
            .stdout(std::fs::File::create(&log).unwrap())
            .stderr(std::fs::File::create(&errors).unwrap())
            .spawn()
            .expect("start jack_midi_dump");
        // Until its port is there: a client that could not register it exits, and says why.
        let start = Instant::now();
        loop {
            let ports = jack.ports();
            if ports.lines().any(|l| l.trim() == "listener:input") {
                return Listener { child, log };
            }
            let exited = child.try_wait().expect("jack_midi_dump's status");
            assert!(
                exited.is_none() && start.elapsed() < Duration::from_secs(60),
                "jack_midi_dump has no port listener:input ({}): {}\nthe server's ports: {ports}",
                exited.map_or("still not there after a minute".to_string(), |s| s
                    .to_string()),
                std::fs::read_to_string(&errors).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The events received so far: (time s, bytes), in order.
    fn events(&self) -> Vec<(f64, Vec<u8>)> {
        // `  122624: 90 3c 64 note on  (channel  0): pitch  60, velocity 100`
        std::fs::read_to_string(&self.log)
            .unwrap()
            .lines()
            .filter_map(|line| {
                let (frame, rest) = line.split_once(':')?;
                let frame: f64 = frame.trim().parse().ok()?;
                let bytes = rest
                    .split_whitespace()
                    .map_while(|w| {
                        (w.len() == 2)
                            .then(|| u8::from_str_radix(w, 16).ok())
                            .flatten()
                    })
                    .collect();
                Some((frame / JACK_RATE_HZ, bytes))
            })
            .collect()
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        terminate(&mut self.child);
    }
}

/// rigs/midi.toml as shipped, with the listener as its port, and the library given by path
/// (`Some`) or found by its name, `midiout` (`None`).
fn rig_for(library: Option<&Path>, dir: &Path, port: &str) -> PathBuf {
    let shipped = std::fs::read_to_string(workspace_root().join("rigs/midi.toml")).unwrap();
    assert!(shipped.contains("plugin = \"midiout\"") && shipped.contains("port = \"FLUID\""));
    let mut rig = shipped.replace("port = \"FLUID\"", &format!("port = {port:?}"));
    if let Some(library) = library {
        rig = rig.replace(
            "plugin = \"midiout\"",
            &format!("path = {:?}", library.display().to_string()),
        );
    }
    let file = dir.join("midi-rig.toml");
    std::fs::write(&file, rig).unwrap();
    file
}

/// `servoscore` talking to this JACK server, with `dir` as its per-user data folder (where
/// `plugins install` puts a library).
fn servoscore(jack: &Jack, dir: &Path) -> Command {
    let mut command = jack.client(servoscore_bin());
    command.current_dir(dir).env("XDG_DATA_HOME", dir);
    command
}

fn play(jack: &Jack, dir: &Path, score: &str, rig: &Path) -> Output {
    let file = dir.join("tune.score");
    std::fs::write(&file, score).unwrap();
    servoscore(jack, dir)
        .arg("play")
        .arg(&file)
        .arg("--rig")
        .arg(rig)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .expect("run servoscore play")
}

/// A sounding note: the key, the bend in force at its onset (semitones) and its onset and end.
#[derive(Debug)]
struct Heard {
    key: u8,
    bend: f64,
    on_s: f64,
    off_s: Option<f64>,
}

fn notes(events: &[(f64, Vec<u8>)], bend_range: f64) -> Vec<Heard> {
    let mut bend = 0.0;
    let mut heard: Vec<Heard> = Vec::new();
    for (t, m) in events {
        match m.as_slice() {
            [0xE0, lsb, msb] => {
                let value = (u16::from(*msb) << 7) | u16::from(*lsb);
                bend = (f64::from(value) - 8192.0) / 8192.0 * bend_range;
            }
            [0x90, key, velocity] if *velocity > 0 => {
                assert!(
                    heard.last().is_none_or(|h| h.off_s.is_some()),
                    "a note-on while another sounds: {events:?}"
                );
                heard.push(Heard {
                    key: *key,
                    bend,
                    on_s: *t,
                    off_s: None,
                });
            }
            [0x80, key, _] => {
                let last = heard.last_mut().expect("a note-off after its note-on");
                assert_eq!(last.key, *key, "the note-off is the sounding note's");
                last.off_s = Some(*t);
            }
            _ => {}
        }
    }
    heard
}

#[test]
fn a_score_played_through_the_midi_plugin_is_heard_in_tune_and_in_time_on_a_midi_port() {
    let library = midi_out_library();
    let dir = tempfile::tempdir().unwrap();
    let jack = Jack::start("midi-play", dir.path());
    let listener = Listener::start(&jack, dir.path());
    // Installed as a user would (`plugins install` checks it first: it opens its own port on
    // this server), then found by the name the shipped rig gives.
    let o = servoscore(&jack, dir.path())
        .args(["plugins", "install"])
        .arg(library)
        .output()
        .unwrap();
    assert_exit(&o, 0);
    assert!(
        dir.path()
            .join("servoscore/plugins/libmidiout.so")
            .is_file(),
        "{}",
        text(&o.stdout)
    );
    let rig = rig_for(None, dir.path(), "listener");

    // Quarter notes at 4=120: an onset every 0.5 s. A sharp and a flat among them.
    let o = play(
        &jack,
        dir.path(),
        "\\tempo 4=120\no4 c4 e g bb | o5 c d c#2 |\n",
        &rig,
    );
    assert_exit(&o, 0);
    // The last events reach the listener in the server's next cycles.
    std::thread::sleep(Duration::from_millis(300));
    let events = listener.events();
    let heard = notes(&events, 2.0);
    let keys: Vec<u8> = heard.iter().map(|h| h.key).collect();
    // C4 E4 G4 B♭4 C5 D5 C♯5.
    assert_eq!(
        keys,
        [60, 64, 67, 70, 72, 74, 73],
        "{events:?}\n{}",
        text(&o.stdout)
    );
    for h in &heard {
        // The nominal calibration the rig plays with is the stem's own law: in tune within a
        // few cents (its interpolation between calibration points).
        assert!(
            h.bend.abs() * 100.0 < 5.0,
            "{h:?} is {:.1} cents off",
            h.bend * 100.0
        );
        let off = h.off_s.expect("every note ends");
        assert!(off > h.on_s, "{h:?}");
    }
    // In time: the onsets half a second apart as the score says (the control loop and the
    // server's 5.3 ms cycles add milliseconds; a loaded machine more).
    for pair in heard.windows(2).take(6) {
        let gap = pair[1].on_s - pair[0].on_s;
        assert!(
            (gap - 0.5).abs() < 0.1,
            "onsets {gap:.3} s apart: {heard:?}"
        );
    }
    // The All Notes Off and centred bend the plugin sends when it opens and closes are not
    // asserted here: JACK applies a new connection from its next cycle and midir cannot say when
    // its last events are out, so on a loaded machine either may be lost with the port; the
    // plugin's own tests check what it sends (voice::tests).
}

#[test]
fn the_midi_plugin_passes_its_check_and_names_a_port_it_cannot_find() {
    let library = midi_out_library();
    let dir = tempfile::tempdir().unwrap();
    let jack = Jack::start("midi-check", dir.path());
    let _listener = Listener::start(&jack, dir.path());

    let config = dir.path().join("midiout.toml");
    std::fs::write(
        &config,
        "port = \"listener\"\n[stem]\ntop = [0.25, 0.10, 0.15]\ntoward = [0.25, 0.30, 0.15]\nnormal = [0.0, 0.0, 1.0]\nlength_mm = 150\n",
    )
    .unwrap();
    let o = servoscore(&jack, dir.path())
        .args(["plugins", "check"])
        .arg(library)
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("kind           hardware"), "{out}");
    assert!(out.contains("bend_range_semitones"), "{out}");
    assert!(out.contains("all passed"), "{out}");

    // A synthesiser that is not there: the error names what was asked for and what there is.
    let rig = rig_for(Some(library), dir.path(), "fluid");
    let o = play(&jack, dir.path(), "c4 d e f\n", &rig);
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("no MIDI output port's name contains \"fluid\"")
            && err.contains("listener:input"),
        "{err}"
    );
}
