//! Audio from a real input device: the microphone servoscore listens to the instrument with.
//!
//! ```text
//! device (cpal: ALSA on Linux) ──callback──▶ mixdown or one channel (mix) ──▶ SPSC ring (rtrb)
//!   + one time mark per callback (the driver's capture time, or arrival − buffer duration,
//!     less latency_ms)                                      overruns counted, never blocking
//! ring ──Capture::read──▶ resampler to the detector's rate (resample) ──▶ chunk + Instant of
//!                                                                          its first sample
//! chunks ──tuner::listen──▶ PitchDetector (servoscore-listen) 20× a second ──▶ readings
//! ```
//!
//! The device side needs the cargo feature `cpal` (and, on Linux, libasound2-dev and
//! pkg-config to build). Without it the crate still builds and its device functions return
//! [`CaptureError::NotBuilt`]; everything else (mixdown, resampler, ring, timestamps, tuner) is
//! plain Rust and tested without a device.
//!
//! The callback neither locks nor allocates: it converts and mixes each frame straight into the
//! ring's free slots and pushes one time mark; what does not fit (the reader was late) is
//! dropped and counted ([`Capture::overruns`]).

pub mod clock;
pub mod mix;
pub mod playback;
pub mod resample;
pub mod ring;
pub mod roundtrip;
pub mod tuner;

#[cfg(feature = "cpal")]
mod device;

use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, Mutex};

pub use clock::Clock;
pub use mix::ChannelPick;
pub use playback::{Feed, PlaybackConfig, PlaybackStats};
pub use resample::Resampler;
pub use ring::ChunkInfo;

/// What went wrong with an audio input, saying what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("servoscore was built without audio capture: rebuild with --features microphone")]
    NotBuilt,
    #[error("no audio {side} device matches '{spec}'; the {side}s are: {}", list_or_none(.available))]
    NoDevice {
        side: &'static str,
        spec: String,
        available: Vec<String>,
    },
    #[error(
        "there is no default audio input device: connect a microphone (or start PulseAudio/PipeWire) and check `servoscore devices`"
    )]
    NoDefault,
    #[error(
        "there is no default audio output device: connect one (or start PulseAudio/PipeWire), or name one with --sound-out"
    )]
    NoDefaultOutput,
    #[error("cannot list the audio devices: {0}")]
    Host(String),
    #[error("the input '{device}' cannot be used so: {reason}")]
    Config { device: String, reason: String },
    #[error("cannot open the input '{device}': {reason}")]
    Open { device: String, reason: String },
    #[error("the input '{device}' failed while capturing: {reason}")]
    Stream { device: String, reason: String },
    #[error(
        "no audio came from '{device}' for {seconds} s: is it muted, unplugged or taken by another program?"
    )]
    NoAudio { device: String, seconds: f64 },
    #[error("cannot set up the pitch detector: {0}")]
    Detector(#[from] servoscore_listen::DetectorError),
}

fn list_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none (is a microphone connected, and is libasound2-plugins installed for PulseAudio?)"
            .to_string()
    } else {
        names.join(", ")
    }
}

/// A stream's errors as its driver reported them (cpal's error callback, not the data
/// callback): a fatal one (the device is gone) ends the stream; the others (an xrun the driver
/// recovered from, a sound server's hiccup) are counted and the stream goes on.
#[derive(Debug, Default)]
pub struct StreamErrors {
    fatal: Option<String>,
    recovered: u64,
    last: Option<String>,
}

impl StreamErrors {
    /// Records one error; `fatal` when the stream cannot go on.
    pub fn record(&mut self, fatal: bool, message: String) {
        if fatal {
            self.fatal.get_or_insert(message);
        } else {
            self.recovered += 1;
            self.last = Some(message);
        }
    }

    /// The errors the stream went on after, and the last of them.
    pub fn recovered(&self) -> (u64, Option<&str>) {
        (self.recovered, self.last.as_deref())
    }
}

/// Which input to open: `default`, an index from [`input_devices`], or a name (exact, else the
/// one device whose name contains it, case-insensitively).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum DeviceSpec {
    #[default]
    Default,
    Index(usize),
    Name(String),
}

impl FromStr for DeviceSpec {
    type Err = std::convert::Infallible;

    fn from_str(s: &str) -> Result<DeviceSpec, Self::Err> {
        let s = s.trim();
        Ok(if s.is_empty() || s.eq_ignore_ascii_case("default") {
            DeviceSpec::Default
        } else if let Ok(i) = s.parse::<usize>() {
            DeviceSpec::Index(i)
        } else {
            DeviceSpec::Name(s.to_string())
        })
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Default => f.write_str("default"),
            DeviceSpec::Index(i) => write!(f, "{i}"),
            DeviceSpec::Name(n) => f.write_str(n),
        }
    }
}

/// How to open an input (the rig's `[audio]` table holds the same keys; see
/// docs/microphone.md).
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureConfig {
    pub device: DeviceSpec,
    /// `None`: the mean of all channels; `Some(c)`: channel `c` (from 0).
    pub channel: Option<u16>,
    /// The rate to ask the device for, Hz; `None`: its default.
    pub sample_rate: Option<u32>,
    /// The rate of the chunks read, Hz (the detector's); `None`: the device's rate.
    pub output_rate: Option<u32>,
    /// Input latency the driver does not see (microphone, converter), ms, subtracted from
    /// every chunk's time.
    pub latency_ms: f64,
    /// How much audio the ring holds before samples are dropped, s.
    pub buffer_s: f64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        CaptureConfig {
            device: DeviceSpec::Default,
            channel: None,
            sample_rate: None,
            output_rate: None,
            latency_ms: 0.0,
            buffer_s: 2.0,
        }
    }
}

/// A device's stream format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamFormat {
    pub sample_rate: u32,
    pub channels: u16,
    /// The sample format (`f32`, `i16`, …).
    pub sample_format: String,
}

/// One input device as [`input_devices`] lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Its index, for `--device N`.
    pub index: usize,
    pub name: String,
    /// The host's identifier (the ALSA PCM name on Linux).
    pub id: String,
    pub is_default: bool,
    /// Its default input format, when it has one.
    pub default_config: Option<StreamFormat>,
    /// The common rates it supports (8 kHz … 192 kHz), and its range's ends.
    pub sample_rates: Vec<u32>,
    /// The channel counts it supports.
    pub channels: Vec<u16>,
}

/// The rates listed for a device when its range contains them.
pub const COMMON_RATES: [u32; 11] = [
    8_000, 11_025, 16_000, 22_050, 32_000, 44_100, 48_000, 88_200, 96_000, 176_400, 192_000,
];

/// The rates a device supporting `ranges` (min, max) offers: the common ones inside, and each
/// range's ends within 1 kHz–768 kHz (plugins that take anything report 1 Hz … 4 GHz), sorted.
pub fn rates_in(ranges: &[(u32, u32)]) -> Vec<u32> {
    let mut rates: Vec<u32> = COMMON_RATES
        .iter()
        .copied()
        .filter(|r| ranges.iter().any(|&(lo, hi)| (lo..=hi).contains(r)))
        .collect();
    for &(lo, hi) in ranges {
        rates.extend(
            [lo, hi]
                .into_iter()
                .filter(|r| (1_000..=768_000).contains(r)),
        );
    }
    rates.sort_unstable();
    rates.dedup();
    rates
}

/// The input devices of the platform's default host (ALSA on Linux).
pub fn input_devices() -> Result<Vec<DeviceInfo>, CaptureError> {
    #[cfg(feature = "cpal")]
    {
        device::input_devices()
    }
    #[cfg(not(feature = "cpal"))]
    {
        Err(CaptureError::NotBuilt)
    }
}

/// Opens an input and starts capturing into the ring.
pub fn open(config: &CaptureConfig) -> Result<Capture, CaptureError> {
    #[cfg(feature = "cpal")]
    {
        device::open(config)
    }
    #[cfg(not(feature = "cpal"))]
    {
        let _ = config;
        Err(CaptureError::NotBuilt)
    }
}

/// A running capture: read it with [`read`](Self::read); dropping it stops the stream.
pub struct Capture {
    reader: ring::Reader,
    device: String,
    format: StreamFormat,
    latency_ms: f64,
    /// The stream's errors, set by cpal's error callback (not the data callback).
    error: Arc<Mutex<StreamErrors>>,
    #[cfg(feature = "cpal")]
    _stream: cpal::Stream,
}

impl fmt::Debug for Capture {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Capture")
            .field("device", &self.device)
            .field("format", &self.format)
            .field("rate", &self.rate())
            .field("latency_ms", &self.latency_ms)
            .finish_non_exhaustive()
    }
}

impl Capture {
    /// The device's name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// The format the device delivers.
    pub fn format(&self) -> &StreamFormat {
        &self.format
    }

    /// The rate of the samples read, Hz.
    pub fn rate(&self) -> u32 {
        self.reader.rate()
    }

    /// The latency correction applied to the times, ms.
    pub fn latency_ms(&self) -> f64 {
        self.latency_ms
    }

    /// The clock the chunks' `start_ns` are on.
    pub fn clock(&self) -> &Clock {
        self.reader.clock()
    }

    /// Samples dropped so far because the reader was late (at the device's rate).
    pub fn overruns(&self) -> u64 {
        self.reader.overruns()
    }

    /// Device samples received so far.
    pub fn received(&self) -> u64 {
        self.reader.received()
    }

    /// The driver errors the stream recovered from so far (xruns and the like: each may have
    /// lost audio). Cheap enough for every control cycle.
    pub fn recovered_error_count(&self) -> u64 {
        self.error.lock().map_or(0, |e| e.recovered().0)
    }

    /// The count of [`recovered_error_count`](Self::recovered_error_count) and the last
    /// error's text (a copy: for reports, not for every control cycle).
    pub fn recovered_errors(&self) -> (u64, Option<String>) {
        self.error.lock().map_or((0, None), |e| {
            let (n, last) = e.recovered();
            (n, last.map(str::to_string))
        })
    }

    /// Appends every sample available now (mono, at [`rate`](Self::rate)) to `out`; `None` when
    /// none has arrived since the last read. An error when the stream has failed.
    pub fn read(&mut self, out: &mut Vec<f32>) -> Result<Option<ChunkInfo>, CaptureError> {
        if let Some(reason) = self.error.lock().ok().and_then(|e| e.fatal.clone()) {
            return Err(CaptureError::Stream {
                device: self.device.clone(),
                reason,
            });
        }
        Ok(self.reader.read(out))
    }
}

/// Opens an output and starts playing what is pushed into the returned [`Feed`] (silence until
/// then); the [`Playback`] keeps the stream, dropping it stops.
pub fn open_output(config: &PlaybackConfig) -> Result<(Playback, Feed), CaptureError> {
    #[cfg(feature = "cpal")]
    {
        device::open_output(config)
    }
    #[cfg(not(feature = "cpal"))]
    {
        let _ = config;
        Err(CaptureError::NotBuilt)
    }
}

/// A running output; dropping it stops the stream. `[the thread that opened it]`
pub struct Playback {
    device: String,
    format: StreamFormat,
    counters: Arc<playback::Counters>,
    error: Arc<Mutex<StreamErrors>>,
    #[cfg(feature = "cpal")]
    _stream: cpal::Stream,
}

impl fmt::Debug for Playback {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Playback")
            .field("device", &self.device)
            .field("format", &self.format)
            .finish_non_exhaustive()
    }
}

impl Playback {
    /// The device's name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// The format the device plays.
    pub fn format(&self) -> &StreamFormat {
        &self.format
    }

    /// What it has played, dropped and missed so far.
    pub fn stats(&self) -> PlaybackStats {
        self.counters.stats()
    }

    /// The stream's error, if it has failed.
    pub fn error(&self) -> Option<CaptureError> {
        self.error
            .lock()
            .ok()
            .and_then(|e| e.fatal.clone())
            .map(|reason| CaptureError::Stream {
                device: self.device.clone(),
                reason,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_specs_parse() {
        assert_eq!(
            "default".parse::<DeviceSpec>().unwrap(),
            DeviceSpec::Default
        );
        assert_eq!("".parse::<DeviceSpec>().unwrap(), DeviceSpec::Default);
        assert_eq!("2".parse::<DeviceSpec>().unwrap(), DeviceSpec::Index(2));
        assert_eq!(
            "USB Audio".parse::<DeviceSpec>().unwrap(),
            DeviceSpec::Name("USB Audio".into())
        );
        assert_eq!(DeviceSpec::Index(3).to_string(), "3");
    }

    #[test]
    fn rates_are_the_common_ones_in_range_and_the_ends() {
        assert_eq!(rates_in(&[(44_100, 48_000)]), vec![44_100, 48_000]);
        assert_eq!(
            rates_in(&[(4_000, 30_000)]),
            vec![4_000, 8_000, 11_025, 16_000, 22_050, 30_000]
        );
        assert!(rates_in(&[]).is_empty());
        assert_eq!(rates_in(&[(1, u32::MAX)]).len(), COMMON_RATES.len());
    }

    #[cfg(not(feature = "cpal"))]
    #[test]
    fn without_the_feature_the_device_functions_say_how_to_get_them() {
        let e = open(&CaptureConfig::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "servoscore was built without audio capture: rebuild with --features microphone"
        );
        assert!(matches!(input_devices(), Err(CaptureError::NotBuilt)));
    }
}
