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

/// The stream config to open: the default one, at the requested rate when one is asked for.
fn choose(
    device: &cpal::Device,
    name: &str,
    rate: Option<u32>,
) -> Result<cpal::SupportedStreamConfig, CaptureError> {
    let config_error = |reason: String| CaptureError::Config {
        device: name.to_string(),
        reason,
    };
    let default = device
        .default_input_config()
        .map_err(|e| config_error(format!("it has no default input format ({e})")))?;
    let Some(rate) = rate else {
        return Ok(default);
    };
    if rate == default.sample_rate() {
        return Ok(default);
    }
    let ranges: Vec<_> = device
        .supported_input_configs()
        .map_err(|e| config_error(e.to_string()))?
        .collect();
    // Prefer the default's channels and format, then its channels, then anything at that rate.
    let score = |c: &cpal::SupportedStreamConfigRange| {
        (c.channels() == default.channels()) as u8 * 2
            + (c.sample_format() == default.sample_format()) as u8
    };
    ranges
        .iter()
        .filter(|c| c.contains_rate(rate))
        .max_by_key(|c| score(c))
        .map(|c| c.with_sample_rate(rate))
        .ok_or_else(|| {
            config_error(format!(
                "it does not capture at {rate} Hz (it offers {:?} Hz)",
                rates_in(
                    &ranges
                        .iter()
                        .map(|c| (c.min_sample_rate(), c.max_sample_rate()))
                        .collect::<Vec<_>>()
                )
            ))
        })
}

pub fn open(config: &CaptureConfig) -> Result<Capture, CaptureError> {
    let host = cpal::default_host();
    let device = find(&host, &config.device, Side::Input)?;
    let name = name_of(&device);
    let supported = choose(&device, &name, config.sample_rate)?;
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
    let format = StreamFormat {
        sample_rate: rate,
        channels,
        sample_format: supported.sample_format().to_string(),
    };
    let error = Arc::new(Mutex::new(StreamErrors::default()));
    // 10 ms periods where the device allows (the tuner's updates then see fresh audio).
    let fixed = period_of(&supported);
    let mut last_error = String::new();
    for buffer_size in [fixed, Some(cpal::BufferSize::Default)]
        .into_iter()
        .flatten()
    {
        let stream_config = cpal::StreamConfig {
            channels,
            sample_rate: rate,
            buffer_size,
        };
        let (writer, reader) = ring(
            capacity,
            channels,
            pick,
            rate,
            out_rate,
            clock,
            config.latency_ms,
        );
        match build(
            &device,
            &stream_config,
            supported.sample_format(),
            writer,
            clock,
            error.clone(),
        ) {
            Ok(stream) => {
                stream.play().map_err(|e| CaptureError::Open {
                    device: name.clone(),
                    reason: e.to_string(),
                })?;
                return Ok(Capture {
                    reader,
                    device: name,
                    format,
                    latency_ms: config.latency_ms,
                    error,
                    _stream: stream,
                });
            }
            Err(e) => last_error = e,
        }
    }
    Err(CaptureError::Open {
        device: name,
        reason: last_error,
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
    let config_error = |reason: String| CaptureError::Config {
        device: name.clone(),
        reason,
    };
    let default = device
        .default_output_config()
        .map_err(|e| config_error(format!("it has no default output format ({e})")))?;
    let supported = match config.sample_rate {
        Some(rate) if rate != default.sample_rate() => device
            .supported_output_configs()
            .map_err(|e| config_error(e.to_string()))?
            .filter(|c| c.contains_rate(rate) && c.sample_format() == SampleFormat::F32)
            .max_by_key(|c| c.channels() == default.channels())
            .map(|c| c.with_sample_rate(rate))
            .ok_or_else(|| config_error(format!("it does not play f32 at {rate} Hz")))?,
        _ => default,
    };
    if supported.sample_format() != SampleFormat::F32 {
        return Err(config_error(format!(
            "it plays {} by default; servoscore plays f32 (use a PulseAudio/PipeWire output or plughw:)",
            supported.sample_format()
        )));
    }
    let (rate, channels) = (supported.sample_rate(), supported.channels());
    let mut last_error = String::new();
    for buffer_size in [period_of(&supported), Some(cpal::BufferSize::Default)]
        .into_iter()
        .flatten()
    {
        let stream_config = cpal::StreamConfig {
            channels,
            sample_rate: rate,
            buffer_size,
        };
        let (feed, mut source, counters) = playback::channel(config, rate);
        let error = Arc::new(Mutex::new(StreamErrors::default()));
        let (callback_counters, error_slot) = (counters.clone(), error.clone());
        let built = device.build_output_stream::<f32, _, _>(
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
        );
        match built {
            Ok(stream) => {
                stream.play().map_err(|e| CaptureError::Open {
                    device: name.clone(),
                    reason: e.to_string(),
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
                return Ok((playback, feed));
            }
            Err(e) => last_error = e.to_string(),
        }
    }
    Err(CaptureError::Open {
        device: name,
        reason: last_error,
    })
}
