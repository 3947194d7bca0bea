//! The cpal side: listing inputs and opening one into the ring (feature `cpal`).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use cpal::{FromSample, SampleFormat, SizedSample};

use crate::clock::{Clock, first_sample_ns};
use crate::mix::ChannelPick;
use crate::ring::{Writer, ring};
use crate::{Capture, CaptureConfig, CaptureError, DeviceInfo, DeviceSpec, StreamFormat, rates_in};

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

fn inputs(host: &cpal::Host) -> Result<Vec<cpal::Device>, CaptureError> {
    Ok(host.input_devices().map_err(host_error)?.collect())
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

/// The device `spec` names.
fn find(host: &cpal::Host, spec: &DeviceSpec) -> Result<cpal::Device, CaptureError> {
    let devices = || inputs(host);
    let missing = |devices: &[cpal::Device]| CaptureError::NoDevice {
        spec: spec.to_string(),
        available: devices
            .iter()
            .enumerate()
            .map(|(i, d)| format!("{i}: {} ({})", name_of(d), id_of(d)))
            .collect(),
    };
    match spec {
        DeviceSpec::Default => host.default_input_device().ok_or(CaptureError::NoDefault),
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
    let device = find(&host, &config.device)?;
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
    let error = Arc::new(Mutex::new(None));
    // 10 ms periods where the device allows (the tuner's updates then see fresh audio); the
    // driver's default otherwise.
    let period = rate / 100;
    let fixed = match supported.buffer_size() {
        cpal::SupportedBufferSize::Range { min, max } if (*min..=*max).contains(&period) => {
            Some(cpal::BufferSize::Fixed(period))
        }
        _ => None,
    };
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
        let (writer, reader) = ring(capacity, channels, pick, rate, out_rate, clock);
        match build(
            &device,
            &stream_config,
            supported.sample_format(),
            writer,
            clock,
            config.latency_ms,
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
    latency_ms: f64,
    error: Arc<Mutex<Option<String>>>,
) -> Result<cpal::Stream, String> {
    macro_rules! typed {
        ($($f:ident => $t:ty),* $(,)?) => {
            match format {
                $(SampleFormat::$f => stream::<$t>(device, config, writer, clock, latency_ms, error),)*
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
    latency_ms: f64,
    error: Arc<Mutex<Option<String>>>,
) -> Result<cpal::Stream, String>
where
    T: SizedSample + Send + 'static,
    f32: FromSample<T>,
{
    let (rate, channels) = (config.sample_rate, usize::from(config.channels.max(1)));
    device
        .build_input_stream::<T, _, _>(
            *config,
            move |data: &[T], info: &cpal::InputCallbackInfo| {
                // Realtime: no lock, no allocation. The driver's capture time is relative to
                // its callback time; both are on the stream's own clock, so the delay between
                // them is anchored at this callback's arrival on ours.
                let arrival = clock.now_ns();
                let ts = info.timestamp();
                let delay: Option<Duration> = ts.callback.checked_duration_since(ts.capture);
                let first =
                    first_sample_ns(arrival, delay, data.len() / channels, rate, latency_ms);
                writer.push(data, first, <f32 as FromSample<T>>::from_sample_);
            },
            move |e| {
                if let Ok(mut slot) = error.lock() {
                    slot.get_or_insert_with(|| e.to_string());
                }
            },
            Some(Duration::from_secs(5)),
        )
        .map_err(|e| e.to_string())
}
