//! What the real-capture tests share: their own PulseAudio daemon with a null sink whose
//! monitor is the default source (docs: /work/shared/reference/audio-capture.md, and
//! docs/microphone.md), a synthesised WAV of held notes, `paplay`, and onset detection.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const INSTALL: &str = "apt-get install -y --no-install-recommends pulseaudio pulseaudio-utils alsa-utils libasound2-plugins libasound2-dev pkg-config";

/// A PulseAudio daemon of this test's own, killed by its pid when dropped (also when the test
/// fails: this is a guard).
pub struct Pulse {
    child: Child,
    pub dir: tempfile::TempDir,
}

impl Pulse {
    /// Starts `pulseaudio` with a null sink `robot`, makes `robot.monitor` the default source
    /// and points this process (its ALSA pulse plugin) at it. Panics, saying what to install,
    /// when PulseAudio is not there. Call once per test binary, before any audio is opened
    /// (it sets this process's environment).
    pub fn start() -> Pulse {
        for tool in ["pulseaudio", "pactl", "paplay"] {
            let found = Command::new(tool)
                .arg("--version")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok();
            assert!(
                found,
                "`{tool}` is not installed: this test captures real audio through a PulseAudio null sink and ALSA's pulse plugin; install them with\n  {INSTALL}"
            );
        }
        let plugin = [
            "/usr/lib/x86_64-linux-gnu",
            "/usr/lib/aarch64-linux-gnu",
            "/usr/lib64",
            "/usr/lib",
        ]
        .iter()
        .any(|d| {
            Path::new(d)
                .join("alsa-lib/libasound_module_pcm_pulse.so")
                .exists()
        });
        assert!(
            plugin,
            "ALSA's pulse plugin (libasound_module_pcm_pulse.so) is not installed; install it with\n  {INSTALL}"
        );
        let dir = tempfile::Builder::new()
            .prefix("servoscore-pulse")
            .tempdir()
            .expect("a temporary runtime directory");
        std::fs::set_permissions(
            dir.path(),
            std::os::unix::fs::PermissionsExt::from_mode(0o700),
        )
        .unwrap();
        let log = std::fs::File::create(dir.path().join("pulseaudio.log")).unwrap();
        let child = Command::new("pulseaudio")
            .args([
                "-n",
                "--daemonize=no",
                "--exit-idle-time=-1",
                "--use-pid-file=no",
                "--load=module-native-protocol-unix auth-anonymous=1",
                "--load=module-null-sink sink_name=robot rate=44100 channels=2",
                "--log-target=stderr",
            ])
            .env("XDG_RUNTIME_DIR", dir.path())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| {
                panic!("cannot start pulseaudio ({e}); install it with\n  {INSTALL}")
            });
        let pulse = Pulse { child, dir };
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if pulse.pactl(&["info"]).is_ok() {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "pulseaudio did not come up in 15 s; its log:\n{}",
                pulse.log()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        pulse.pactl(&["set-default-sink", "robot"]).unwrap();
        pulse
            .pactl(&["set-default-source", "robot.monitor"])
            .unwrap();
        // SAFETY: each real-capture test binary holds one test, which calls this before any
        // audio thread (cpal's) exists, so nothing reads the environment concurrently.
        unsafe {
            std::env::set_var("XDG_RUNTIME_DIR", pulse.dir.path());
            std::env::set_var(
                "PULSE_SERVER",
                format!("unix:{}", pulse.dir.path().join("pulse/native").display()),
            );
        }
        pulse
    }

    /// Every client's buffers (ours through ALSA's plugin, the servoscore processes a test
    /// starts) at 20 ms: the latencies are then steady from one stream to the next
    /// (docs/microphone.md; 10 ms is too little for the plugin). Only for tests that need it:
    /// with it `paplay` underran on a busy machine and the sink played silence into the notes.
    pub fn steady_latency(&self) {
        // SAFETY: as in `start`: one test per binary, before any audio thread exists.
        unsafe { std::env::set_var("PULSE_LATENCY_MSEC", "20") };
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn command(&self, tool: &str) -> Command {
        let mut c = Command::new(tool);
        c.env("XDG_RUNTIME_DIR", self.dir.path());
        c
    }

    pub fn pactl(&self, args: &[&str]) -> Result<String, String> {
        let out = self
            .command("pactl")
            .args(args)
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(String::from_utf8_lossy(&out.stdout).into_owned())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    }

    /// Starts `paplay` of `wav` into the sink, with 100 ms of buffer: with 20 ms it underran on a
    /// busy machine (and sometimes an idle one), and the sink played silence into the file's
    /// notes, 3–70 ms of it, which the captured notes' spacing then showed.
    pub fn play(&self, wav: &Path) -> Child {
        self.command("paplay")
            .args(["--device=robot", "--latency-msec=100"])
            .arg(wav)
            .spawn()
            .expect("paplay starts")
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("pulseaudio.log")).unwrap_or_default()
    }
}

impl Drop for Pulse {
    fn drop(&mut self) {
        // Child::kill sends SIGKILL to this child's pid, and only to it.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A played note of the reference file.
#[derive(Debug, Clone, Copy)]
pub struct Note {
    pub name: &'static str,
    pub hz: f64,
    /// Its start in the file, samples.
    pub start: usize,
    pub len: usize,
}

/// Held notes with a few harmonics and 5 ms raised-cosine edges, separated by silence.
pub fn synthesise(
    rate: u32,
    lead_s: f64,
    note_s: f64,
    gap_s: f64,
    tail_s: f64,
) -> (Vec<f32>, Vec<Note>) {
    let r = f64::from(rate);
    let notes = [("A4", 440.0), ("C5", 523.251_130_6), ("E5", 659.255_114_1)];
    let mut samples = vec![0.0f32; (lead_s * r) as usize];
    let mut out = Vec::new();
    let edge = (0.005 * r) as usize;
    for (i, (name, hz)) in notes.into_iter().enumerate() {
        if i > 0 {
            samples.extend(std::iter::repeat_n(0.0, (gap_s * r) as usize));
        }
        let len = (note_s * r) as usize;
        let start = samples.len();
        for n in 0..len {
            let t = n as f64 / r;
            let ramp = |k: usize| {
                if k < edge {
                    0.5 - 0.5 * (std::f64::consts::PI * k as f64 / edge as f64).cos()
                } else {
                    1.0
                }
            };
            let env = ramp(n) * ramp(len - 1 - n);
            let w = 2.0 * std::f64::consts::PI * hz * t;
            let x = 0.3 * w.sin() + 0.15 * (2.0 * w).sin() + 0.07 * (3.0 * w).sin();
            samples.push((env * x) as f32);
        }
        out.push(Note {
            name,
            hz,
            start,
            len,
        });
    }
    samples.extend(std::iter::repeat_n(0.0, (tail_s * r) as usize));
    (samples, out)
}

/// Writes mono 16-bit PCM.
pub fn write_wav(path: &Path, samples: &[f32], rate: u32) -> PathBuf {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for &x in samples {
        w.write_sample((f64::from(x) * 32767.0).round() as i16)
            .unwrap();
    }
    w.finalize().unwrap();
    path.to_path_buf()
}

/// Onsets, fractional samples: where |x| first reaches 10 % of the signal's peak after at least
/// 50 ms below it (linear interpolation between the two samples around the crossing).
pub fn onsets(samples: &[f32], rate: u32) -> Vec<f64> {
    let peak = samples.iter().fold(0.0f32, |m, &x| m.max(x.abs()));
    let threshold = 0.1 * peak;
    let quiet_needed = (0.05 * f64::from(rate)) as usize;
    let mut quiet = quiet_needed;
    let mut out = Vec::new();
    for (i, &x) in samples.iter().enumerate() {
        if x.abs() >= threshold {
            if quiet >= quiet_needed && i > 0 {
                let a = samples[i - 1].abs();
                let frac = f64::from((threshold - a) / (x.abs() - a)).clamp(0.0, 1.0);
                out.push((i - 1) as f64 + frac);
            }
            quiet = 0;
        } else {
            quiet += 1;
        }
    }
    out
}

/// The median of the voiced estimates of `track` whose time is in `from..to` (s), in Hz, with
/// the worst deviation from the median, cents, and the count.
pub fn held_pitch(
    track: &[servoscore_listen::PitchEstimate],
    from: f64,
    to: f64,
) -> (f64, f64, usize) {
    let mut hz: Vec<f64> = track
        .iter()
        .filter(|e| e.time_s >= from && e.time_s <= to && e.hz > 0.0)
        .map(|e| e.hz)
        .collect();
    if hz.is_empty() {
        return (0.0, f64::INFINITY, 0);
    }
    hz.sort_by(f64::total_cmp);
    let median = hz[hz.len() / 2];
    let spread = hz
        .iter()
        .map(|h| (1200.0 * (h / median).log2()).abs())
        .fold(0.0, f64::max);
    (median, spread, hz.len())
}

pub fn cents(a: f64, b: f64) -> f64 {
    1200.0 * (a / b).log2()
}
