//! Audio: WAV files and a level envelope.
//!
//! `servoscore play` records (or simulates) what the robot played and reports, note by note,
//! how loud and how in tune it was. This module holds the pieces that report needs besides the
//! pitch detector ([`servoscore_listen`]):
//!
//! * [`write_wav`] / [`read_wav`]: mono 16-bit PCM out (written atomically, so a crash never
//!   leaves half a file), and any common PCM or float WAV in, mixed down to mono;
//! * [`rms_envelope`]: the RMS level per hop, for onsets and loudness.

use std::io::Cursor;
use std::path::{Path, PathBuf};

/// What went wrong reading or writing audio. Each message is whole (the reason and what to do),
/// so the reasons are plain fields, not error sources that a report would print a second time.
#[derive(Debug, thiserror::Error)]
pub enum AudioError {
    /// The file could not be opened at all (missing, a folder, no permission).
    #[error("cannot open audio file `{}`: {reason}; check the path and that the file is readable", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// Why the system refused.
        reason: std::io::Error,
    },
    /// The file opened but is not a WAV file this module can decode.
    #[error(
        "cannot read `{}` as a WAV file: {reason}; use a RIFF/WAVE file with 8/16/24/32-bit integer or 32-bit float samples (e.g. `ffmpeg -i input -c:a pcm_s16le output.wav`)",
        path.display()
    )]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the WAV decoder found wrong.
        reason: hound::Error,
    },
    /// The samples could not be encoded as WAV (before anything was written to disk).
    #[error("cannot encode WAV audio for `{}`: {reason}", path.display())]
    Encode {
        /// The file that was to be written.
        path: PathBuf,
        /// What the WAV encoder reported.
        reason: hound::Error,
    },
    /// The encoded file could not be written; any previous file at the path is untouched.
    #[error("cannot write audio file `{}`: {reason}; check that the folder exists, is writable and the disk has space", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why the system refused.
        reason: std::io::Error,
    },
    /// A sample rate of zero was asked for.
    #[error("cannot write `{}`: the sample rate must be at least 1 Hz, got {rate_hz} Hz", path.display())]
    BadRate {
        /// The file that was to be written.
        path: PathBuf,
        /// The rate given.
        rate_hz: u32,
    },
}

/// Writes mono `samples` (nominally in −1..1; louder samples are clipped, NaN becomes silence) as
/// a 16-bit PCM WAV file at `rate_hz`.
///
/// The file is encoded in memory and then written atomically (temporary file, then rename), so a
/// failure never leaves a truncated file behind. A sample `x` becomes `round(32768·x)`, clamped to
/// the 16-bit range, which [`read_wav`] maps back to within 1/32768.
pub fn write_wav(path: &Path, samples: &[f32], rate_hz: u32) -> Result<(), AudioError> {
    if rate_hz == 0 {
        return Err(AudioError::BadRate {
            path: path.to_path_buf(),
            rate_hz,
        });
    }
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let encode_err = |reason| AudioError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    let mut bytes = Vec::with_capacity(44 + 2 * samples.len());
    {
        let mut writer =
            hound::WavWriter::new(Cursor::new(&mut bytes), spec).map_err(encode_err)?;
        for &x in samples {
            writer.write_sample(to_i16(x)).map_err(encode_err)?;
        }
        writer.finalize().map_err(encode_err)?;
    }
    crate::files::write_atomic(path, &bytes).map_err(|reason| AudioError::Write {
        path: path.to_path_buf(),
        reason,
    })
}

/// One float sample → 16-bit PCM, clipped; NaN → 0.
fn to_i16(x: f32) -> i16 {
    if x.is_nan() {
        return 0;
    }
    // The clamp keeps the value inside i16, so the cast cannot wrap.
    (f64::from(x) * 32768.0)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// Reads a WAV file → (mono samples, sample rate in Hz).
///
/// Integer samples of any width hound supports (8, 16, 24, 32 bits) are scaled by 1/2^(bits−1)
/// into −1..1; 32-bit float samples are taken as they are (non-finite ones become 0). Several
/// channels are mixed down to mono by averaging each frame; a trailing incomplete frame is
/// dropped.
pub fn read_wav(path: &Path) -> Result<(Vec<f32>, u32), AudioError> {
    let file = std::fs::File::open(path).map_err(|reason| AudioError::Open {
        path: path.to_path_buf(),
        reason,
    })?;
    let decode_err = |reason| AudioError::Decode {
        path: path.to_path_buf(),
        reason,
    };
    let mut reader = hound::WavReader::new(std::io::BufReader::new(file)).map_err(decode_err)?;
    let spec = reader.spec();
    let channels = usize::from(spec.channels.max(1));
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Float => reader
            .samples::<f32>()
            .map(|s| s.map(|x| if x.is_finite() { x } else { 0.0 }))
            .collect::<Result<_, _>>()
            .map_err(decode_err)?,
        hound::SampleFormat::Int => {
            let bits = i32::from(spec.bits_per_sample.clamp(1, 32));
            let scale = 1.0 / 2f64.powi(bits - 1);
            reader
                .samples::<i32>()
                .map(|s| s.map(|x| (f64::from(x) * scale) as f32))
                .collect::<Result<_, _>>()
                .map_err(decode_err)?
        }
    };
    let mono = if channels == 1 {
        interleaved
    } else {
        let inv = 1.0 / channels as f64;
        interleaved
            .chunks_exact(channels)
            .map(|frame| (frame.iter().map(|&x| f64::from(x)).sum::<f64>() * inv) as f32)
            .collect()
    };
    Ok((mono, spec.sample_rate))
}

/// RMS level of consecutive hops of `hop` samples: one value per hop, each over its own `hop`
/// samples (no overlap). A final partial hop gets a value over the samples it has. `hop == 0`
/// gives an empty envelope.
pub fn rms_envelope(samples: &[f32], hop: usize) -> Vec<f32> {
    if hop == 0 {
        return Vec::new();
    }
    samples
        .chunks(hop)
        .map(|chunk| {
            let sum: f64 = chunk.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
            (sum / chunk.len() as f64).sqrt() as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const RATE: f64 = 44_100.0;

    /// Sum of harmonics `k·hz` below Nyquist with amplitude `amp(k)`, `len` samples.
    fn harmonics(hz: f64, len: usize, amp: impl Fn(usize) -> f64) -> Vec<f32> {
        let count = ((RATE / 2.0) / hz).ceil() as usize;
        (0..len)
            .map(|i| {
                let t = i as f64 / RATE;
                (1..count)
                    .filter(|&k| k as f64 * hz < RATE / 2.0)
                    .map(|k| amp(k) * (2.0 * PI * k as f64 * hz * t).sin())
                    .sum::<f64>() as f32
            })
            .collect()
    }

    fn sine(hz: f64, len: usize) -> Vec<f32> {
        harmonics(hz, len, |k| if k == 1 { 0.5 } else { 0.0 })
    }

    fn sawtooth(hz: f64, len: usize) -> Vec<f32> {
        harmonics(hz, len, |k| 0.3 / k as f64)
    }

    #[test]
    fn wav_round_trip() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("tone.wav");
        let mut samples = sawtooth(440.0, 4000);
        samples.extend([1.0, -1.0, 0.0, 1.5, -2.0, f32::NAN]);
        write_wav(&path, &samples, 48_000).expect("write");
        let (back, rate) = read_wav(&path).expect("read");
        assert_eq!(rate, 48_000);
        assert_eq!(back.len(), samples.len());
        for (i, (&a, &b)) in samples.iter().zip(&back).enumerate() {
            let want = if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) };
            assert!(
                (want - b).abs() <= 1.0 / 32768.0,
                "sample {i}: wrote {a}, read {b}"
            );
        }
    }

    #[test]
    fn stereo_float_is_mixed_to_mono() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("stereo.wav");
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 22_050,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        let mut w = hound::WavWriter::create(&path, spec).expect("create");
        for (l, r) in [(0.5f32, -0.5f32), (1.0, 0.0), (0.25, 0.75)] {
            w.write_sample(l).expect("write");
            w.write_sample(r).expect("write");
        }
        w.finalize().expect("finalize");
        let (mono, rate) = read_wav(&path).expect("read");
        assert_eq!(rate, 22_050);
        assert_eq!(mono, vec![0.0, 0.5, 0.5]);
    }

    #[test]
    fn read_errors_name_the_path() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("no-such-take.wav");
        let err = read_wav(&missing).expect_err("missing file");
        assert!(matches!(err, AudioError::Open { .. }), "{err:?}");
        assert!(
            err.to_string().contains(&missing.display().to_string()),
            "{err}"
        );

        let text = dir.path().join("notes.wav");
        std::fs::write(&text, "this is not audio at all, just some text").expect("write");
        let err = read_wav(&text).expect_err("not a WAV");
        assert!(matches!(err, AudioError::Decode { .. }), "{err:?}");
        assert!(
            err.to_string().contains(&text.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn write_error_names_the_path() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("missing-folder").join("take.wav");
        let err = write_wav(&path, &[0.0; 16], 44_100).expect_err("no folder");
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
        let err = write_wav(&dir.path().join("x.wav"), &[0.0], 0).expect_err("zero rate");
        assert!(matches!(err, AudioError::BadRate { .. }), "{err:?}");
    }

    #[test]
    fn rms_of_constant_is_its_level() {
        let env = rms_envelope(&[0.5; 1000], 256);
        assert_eq!(env.len(), 4);
        for v in env {
            assert!((v - 0.5).abs() < 1e-6, "{v}");
        }
        assert!(rms_envelope(&[0.5; 10], 0).is_empty());
        // 441 Hz at 44.1 kHz: 100 samples a period, so each 400-sample hop holds 4 periods.
        let env = rms_envelope(&sine(441.0, 4000), 400);
        assert_eq!(env.len(), 10);
        for v in env {
            assert!((f64::from(v) - 0.5 / 2f64.sqrt()).abs() < 1e-3, "{v}");
        }
    }
}
