//! The cpal side: listing inputs and opening one into the ring (feature `cpal`).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use cpal::{FromSample, SampleFormat, SizedSample};

use crate::clock::Clock;
use crate::mix::ChannelPick;
use crate::playback::{self, Feed, PlaybackConfig};
use crate::ring::{Writer, ring};
use crate::{
    Capture, CaptureConfig, CaptureError, DeviceInfo, DeviceSpec, Playback, StreamErrors,
    StreamFormat, rates_in,
};

/// cpal's error callback: a device or host that is gone ends the stream; the rest (xruns,
/// which cpal's ALSA worker recovers from by itself) are counted.
fn record(errors: &Mutex<StreamErrors>, e: &cpal::Error) {
    let fatal = matches!(
        e.kind(),
        cpal::ErrorKind::DeviceNotAvailable | cpal::ErrorKind::HostUnavailable
    );
    if let Ok(mut errors) = errors.lock() {
        errors.record(fatal, e.to_string());
    }
}

fn host_error(e: impl std::fmt::Display) -> CaptureError {
    CaptureError::Host(e.to_string())
}

fn name_of(device: &cpal::Device) -> String {
    device
        .description()
        .map(|d| d.name().to_string())
        .unwrap_or_else(|_| "(unnamed)".to_string())
}

fn id_of(device: &cpal::Device) -> String {
    device
        .id()
        .map(|id| id.id().to_string())
        .unwrap_or_default()
}

/// Which side of the host's devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Input,
    Output,
}

fn devices_of(host: &cpal::Host, side: Side) -> Result<Vec<cpal::Device>, CaptureError> {
    Ok(match side {
        Side::Input => host.input_devices().map_err(host_error)?.collect(),
        Side::Output => host.output_devices().map_err(host_error)?.collect(),
    })
}

fn inputs(host: &cpal::Host) -> Result<Vec<cpal::Device>, CaptureError> {
    devices_of(host, Side::Input)
}

pub fn input_devices() -> Result<Vec<DeviceInfo>, CaptureError> {
    let host = cpal::default_host();
    let default_id = host.default_input_device().map(|d| id_of(&d));
    let mut out = Vec::new();
    for (index, device) in inputs(&host)?.into_iter().enumerate() {
        let id = id_of(&device);
        let default_config = device.default_input_config().ok().map(|c| StreamFormat {
            sample_rate: c.sample_rate(),
            channels: c.channels(),
            sample_format: c.sample_format().to_string(),
        });
        let (mut ranges, mut channels) = (Vec::new(), Vec::new());
        if let Ok(configs) = device.supported_input_configs() {
            for c in configs {
                ranges.push((c.min_sample_rate(), c.max_sample_rate()));
                channels.push(c.channels());
            }
        }
        channels.sort_unstable();
        channels.dedup();
        out.push(DeviceInfo {
            index,
            name: name_of(&device),
            is_default: default_id.as_deref() == Some(id.as_str()),
            id,
            default_config,
            sample_rates: rates_in(&ranges),
            channels,
        });
    }
    Ok(out)
}

/// The device `spec` names, on `side`.
fn find(host: &cpal::Host, spec: &DeviceSpec, side: Side) -> Result<cpal::Device, CaptureError> {
    let devices = || devices_of(host, side);
    let missing = |devices: &[cpal::Device]| CaptureError::NoDevice {
        side: match side {
            Side::Input => "input",
            Side::Output => "output",
        },
        spec: spec.to_string(),
        available: devices
            .iter()
            .enumerate()
            .map(|(i, d)| format!("{i}: {} ({})", name_of(d), id_of(d)))
            .collect(),
    };
    match spec {
        DeviceSpec::Default => match side {
            Side::Input => host.default_input_device().ok_or(CaptureError::NoDefault),
            Side::Output => host
                .default_output_device()
                .ok_or(CaptureError::NoDefaultOutput),
        },
        DeviceSpec::Index(i) => {
            let mut all = devices()?;
            if *i < all.len() {
                Ok(all.swap_remove(*i))
            } else {
                Err(missing(&all))
            }
        }
        DeviceSpec::Name(name) => {
            let all = devices()?;
            if let Some(i) = all
                .iter()
                .position(|d| name_of(d) == *name || id_of(d) == *name)
            {
                return Ok(all.into_iter().nth(i).expect("found above"));
            }
            let lower = name.to_lowercase();
            let matching: Vec<usize> = (0..all.len())
                .filter(|&i| {
                    name_of(&all[i]).to_lowercase().contains(&lower)
                        || id_of(&all[i]).to_lowercase().contains(&lower)
                })
                .collect();
            match matching.as_slice() {
                [i] => Ok(all.into_iter().nth(*i).expect("found above")),
                _ => Err(missing(&all)),
            }
        }
    }
}

/// The stream config to open on `side`: the device's default, at the requested rate when one
/// is asked for, in `format` when the caller can only take that one.
fn choose(
    device: &cpal::Device,
    name: &str,
    side: Side,
    rate: Option<u32>,
    format: Option<SampleFormat>,
) -> Result<cpal::SupportedStreamConfig, CaptureError> {
    let config_error = |reason: String| CaptureError::Config {
        device: name.to_string(),
        reason,
    };
    let (default, what) = match side {
        Side::Input => (device.default_input_config(), "input"),
        Side::Output => (device.default_output_config(), "output"),
    };
    let default =
        default.map_err(|e| config_error(format!("it has no default {what} format ({e})")))?;
    let rate = rate.unwrap_or(default.sample_rate());
    if rate == default.sample_rate() && format.is_none_or(|f| f == default.sample_format()) {
        return Ok(default);
    }
    let ranges: Vec<_> = match side {
        Side::Input => device
            .supported_input_configs()
            .map_err(|e| config_error(e.to_string()))?
            .collect(),
        Side::Output => device
            .supported_output_configs()
            .map_err(|e| config_error(e.to_string()))?
            .collect(),
    };
    // Prefer the default's channels and format, then its channels, then anything at that rate.
    let score = |c: &cpal::SupportedStreamConfigRange| {
        (c.channels() == default.channels()) as u8 * 2
            + (c.sample_format() == default.sample_format()) as u8
    };
    ranges
        .iter()
        .filter(|c| c.contains_rate(rate) && format.is_none_or(|f| f == c.sample_format()))
        .max_by_key(|c| score(c))
        .map(|c| c.with_sample_rate(rate))
        .ok_or_else(|| {
            let offers = rates_in(
                &ranges
                    .iter()
                    .filter(|c| format.is_none_or(|f| f == c.sample_format()))
                    .map(|c| (c.min_sample_rate(), c.max_sample_rate()))
                    .collect::<Vec<_>>(),
            );
            config_error(match format {
                None => format!("it does not capture at {rate} Hz (it offers {offers:?} Hz)"),
                Some(f) => format!(
                    "it does not play {f} at {rate} Hz (it offers {f} at {offers:?} Hz; use a PulseAudio/PipeWire output or plughw:)"
                ),
            })
        })
}

/// Builds a stream with a 10 ms period where the device allows (fresh audio for the tuner's
/// updates, a short backlog for playback), else the driver's default period; the last error
/// when neither can be built.
fn build_with_period<T>(
    supported: &cpal::SupportedStreamConfig,
    name: &str,
    mut build: impl FnMut(cpal::StreamConfig) -> Result<(cpal::Stream, T), String>,
) -> Result<(cpal::Stream, T), CaptureError> {
    let mut last_error = String::new();
    for buffer_size in [period_of(supported), Some(cpal::BufferSize::Default)]
        .into_iter()
        .flatten()
    {
        let config = cpal::StreamConfig {
            channels: supported.channels(),
            sample_rate: supported.sample_rate(),
            buffer_size,
        };
        match build(config) {
            Ok((stream, made)) => {
                stream.play().map_err(|e| CaptureError::Open {
                    device: name.to_string(),
                    reason: e.to_string(),
                })?;
                return Ok((stream, made));
            }
            Err(e) => last_error = e,
        }
    }
    Err(CaptureError::Open {
        device: name.to_string(),
        reason: last_error,
    })
}

pub fn open(config: &CaptureConfig) -> Result<Capture, CaptureError> {
    let host = cpal::default_host();
    let device = find(&host, &config.device, Side::Input)?;
    let name = name_of(&device);
    let supported = choose(&device, &name, Side::Input, config.sample_rate, None)?;
    let (rate, channels) = (supported.sample_rate(), supported.channels());
    let pick = ChannelPick::from_option(config.channel);
    pick.check(channels)
        .map_err(|reason| CaptureError::Config {
            device: name.clone(),
            reason,
        })?;
    let out_rate = config.output_rate.unwrap_or(rate);
    let clock = Clock::new();
    let capacity = ((config.buffer_s.max(0.05)) * f64::from(rate)).ceil() as usize;
    let error = Arc::new(Mutex::new(StreamErrors::default()));
    let (stream, reader) = build_with_period(&supported, &name, |stream_config| {
        let (writer, reader) = ring(
            capacity,
            channels,
            pick,
            rate,
            out_rate,
            clock,
            config.latency_ms,
        );
        let stream = build(
            &device,
            &stream_config,
            supported.sample_format(),
            writer,
            clock,
            error.clone(),
        )?;
        Ok((stream, reader))
    })?;
    Ok(Capture {
        reader,
        device: name,
        format: StreamFormat {
            sample_rate: rate,
            channels,
            sample_format: supported.sample_format().to_string(),
        },
        latency_ms: config.latency_ms,
        error,
        _stream: stream,
    })
}

fn build(
    device: &cpal::Device,
    config: &cpal::StreamConfig,
    format: SampleFormat,
    writer: Writer,
    clock: Clock,
    error: Arc<Mutex<StreamErrors>>,
) -> Result<cpal::Stream, String> {
    macro_rules! typed {
        ($($f:ident => $t:ty),* $(,)?) => {
            match format {
                $(SampleFormat::$f => stream::<$t>(device, config, writer, clock, error),)*
                other => Err(format!("its sample format {other} is not supported")),
            }
        };
    }
    typed!(F32 => f32, I16 => i16, I32 => i32, U16 => u16, U8 => u8, I8 => i8, F64 => f64, U32 => u32)
}

fn stream<T>(
    device: &cpal::Device,
    config: &cpal::StreamConfig,
    mut writer: Writer,
    clock: Clock,
    error: Arc<Mutex<StreamErrors>>,
) -> Result<cpal::Stream, String>
where
    T: SizedSample + Send + 'static,
    f32: FromSample<T>,
{
    device
        .build_input_stream::<T, _, _>(
            *config,
            move |data: &[T], _: &cpal::InputCallbackInfo| {
                // Realtime: no lock, no allocation. Only the arrival is kept: the reader dates
                // the samples from their count and the arrivals (clock::StreamOrigin), which
                // the drivers' delay reports cannot spoil.
                writer.push(data, clock.now_ns(), <f32 as FromSample<T>>::from_sample_);
            },
            move |e| record(&error, &e),
            Some(Duration::from_secs(5)),
        )
        .map_err(|e| e.to_string())
}

/// The period to ask for: 10 ms where the device allows, the driver's default otherwise.
fn period_of(supported: &cpal::SupportedStreamConfig) -> Option<cpal::BufferSize> {
    let period = supported.sample_rate() / 100;
    match supported.buffer_size() {
        cpal::SupportedBufferSize::Range { min, max } if (*min..=*max).contains(&period) => {
            Some(cpal::BufferSize::Fixed(period))
        }
        _ => None,
    }
}

pub fn open_output(config: &PlaybackConfig) -> Result<(Playback, Feed), CaptureError> {
    let host = cpal::default_host();
    let device = find(&host, &config.device, Side::Output)?;
    let name = name_of(&device);
    let supported = choose(
        &device,
        &name,
        Side::Output,
        config.sample_rate,
        Some(SampleFormat::F32),
    )?;
    let (rate, channels) = (supported.sample_rate(), supported.channels());
    let error = Arc::new(Mutex::new(StreamErrors::default()));
    let (stream, (feed, counters)) = build_with_period(&supported, &name, |stream_config| {
        let (feed, mut source, counters) = playback::channel(config, rate);
        let (callback_counters, error_slot) = (counters.clone(), error.clone());
        let stream = device
            .build_output_stream::<f32, _, _>(
                stream_config,
                move |data: &mut [f32], info: &cpal::OutputCallbackInfo| {
                    let ts = info.timestamp();
                    callback_counters.report_delay(
                        ts.playback
                            .checked_duration_since(ts.callback)
                            .map(|d| d.as_nanos() as u64),
                    );
                    source.fill(data, usize::from(channels));
                },
                move |e| record(&error_slot, &e),
                Some(Duration::from_secs(5)),
            )
            .map_err(|e| e.to_string())?;
        Ok((stream, (feed, counters)))
    })?;
    let playback = Playback {
        device: name,
        format: StreamFormat {
            sample_rate: rate,
            channels,
            sample_format: "f32".into(),
        },
        counters,
        error,
        _stream: stream,
    };
    Ok((playback, feed))
}
