//! Listening on another machine (`servoscore ros2-listen`), as the study's second computer
//! did: the robot's sound from an `audio_common_msgs/AudioDataStamped` topic, the streaming
//! pitch detector over it, and the pitch track published back as a topic,
//! `servoscore_msgs/msg/PitchEstimate` (below), one message per hop.
//!
//! Each estimate is stamped with the ROS time of its frame's centre sample, counted from the
//! stamp of the chunk that sample came in: the track lines up with the robot's joint states
//! whatever the network delay. Thread rule: one thread, [`PitchListener::serve`] until `stop`.

use std::net::IpAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration as StdDuration, Instant};

use ros2_client::{Message, MessageTypeName, Node, Publisher, Subscription};
use serde::{Deserialize, Serialize};
use servoscore_listen::{DetectorSettings, PitchDetector};

use crate::msgs::{self, AudioDataStamped, AudioInfo, Header, Time};
use crate::{Ros2Error, dds};

/// `servoscore_msgs/msg/PitchEstimate`:
///
/// ```text
/// std_msgs/Header header   # stamp: the ROS time of the analysed frame's centre sample
/// float64 hz               # the fundamental, Hz; 0 when the frame is unvoiced
/// float64 confidence       # the frame's clarity, 0..1 (1: perfectly periodic)
/// ```
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PitchEstimateMsg {
    pub header: Header,
    pub hz: f64,
    pub confidence: f64,
}
impl Message for PitchEstimateMsg {}

pub fn pitch_estimate_type() -> MessageTypeName {
    MessageTypeName::new("servoscore_msgs", "PitchEstimate")
}

/// What `servoscore ros2-listen` listens to and where it publishes.
#[derive(Debug, Clone)]
pub struct ListenerOptions {
    pub domain_id: u16,
    pub interfaces: Vec<IpAddr>,
    pub namespace: String,
    /// The sound (its `audio_info` beside it gives the format).
    pub audio_topic: String,
    /// Where the pitch track goes.
    pub pitch_topic: String,
    /// The detector's range, Hz (the instrument's).
    pub min_hz: f64,
    pub max_hz: f64,
    /// One estimate per hop, ms.
    pub hop_ms: f64,
}

/// What a listening session did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ListenStats {
    pub chunks: u64,
    pub samples: u64,
    /// The sound heard, s.
    pub seconds: f64,
    pub estimates: u64,
    pub voiced: u64,
    /// Chunks whose stamp was not where the previous one ended (a lost or late chunk), and the
    /// largest such jump, ms.
    pub discontinuities: u64,
    pub largest_jump_ms: f64,
}

/// The listener on the ROS 2 graph.
pub struct PitchListener {
    options: ListenerOptions,
    _node: Node,
    audio: Subscription<AudioDataStamped>,
    info: Subscription<AudioInfo>,
    pitch: Publisher<PitchEstimateMsg>,
    detector: Option<PitchDetector>,
    format: String,
    rate_hz: f64,
    /// Samples not yet analysed past, and the ROS time of the first of them, ns.
    buffer: Vec<f32>,
    buffer_start_ns: i64,
    /// The next frame's start within `buffer`.
    next: usize,
    decoded: Vec<f32>,
    stats: ListenStats,
}

impl PitchListener {
    pub fn new(options: ListenerOptions) -> Result<PitchListener, Ros2Error> {
        if !(options.hop_ms.is_finite() && (1.0..=1000.0).contains(&options.hop_ms)) {
            return Err(Ros2Error::Config(format!(
                "the hop of {} ms must be 1–1000 ms",
                options.hop_ms
            )));
        }
        let (_context, mut node) = dds::node(
            options.domain_id,
            &options.interfaces,
            &options.namespace,
            "servoscore_listener",
        )?;
        let dds_error = |what: &str, e: &dyn std::fmt::Debug| Ros2Error::Dds {
            domain: options.domain_id,
            reason: format!("{what}: {e:?}"),
        };
        let audio_name = dds::resolve(&options.namespace, &options.audio_topic);
        let info_name = match audio_name.rsplit_once('/') {
            Some((ns, _)) => format!("{ns}/audio_info"),
            None => "/audio_info".to_string(),
        };
        let pitch_name = dds::resolve(&options.namespace, &options.pitch_topic);
        let a = node
            .create_topic(
                &dds::name(&audio_name)?,
                msgs::audio_stamped_type(),
                &dds::reliable(64),
            )
            .map_err(|e| dds_error(&audio_name, &e))?;
        let i = node
            .create_topic(
                &dds::name(&info_name)?,
                msgs::audio_info_type(),
                &dds::latched(),
            )
            .map_err(|e| dds_error(&info_name, &e))?;
        let p = node
            .create_topic(
                &dds::name(&pitch_name)?,
                pitch_estimate_type(),
                &dds::reliable(64),
            )
            .map_err(|e| dds_error(&pitch_name, &e))?;
        Ok(PitchListener {
            audio: node
                .create_subscription(&a, None)
                .map_err(|e| dds_error(&audio_name, &e))?,
            info: node
                .create_subscription(&i, None)
                .map_err(|e| dds_error(&info_name, &e))?,
            pitch: node
                .create_publisher(&p, None)
                .map_err(|e| dds_error(&pitch_name, &e))?,
            _node: node,
            options,
            detector: None,
            format: String::new(),
            rate_hz: 0.0,
            buffer: Vec::new(),
            buffer_start_ns: 0,
            next: 0,
            decoded: Vec::new(),
            stats: ListenStats::default(),
        })
    }

    /// What it listens to and publishes, for the ready line.
    pub fn describe(&self) -> String {
        let o = &self.options;
        format!(
            "{} on DDS domain {} → the pitch track on {} (servoscore_msgs/msg/PitchEstimate, every {} ms, {:.0}–{:.0} Hz)",
            dds::resolve(&o.namespace, &o.audio_topic),
            o.domain_id,
            dds::resolve(&o.namespace, &o.pitch_topic),
            o.hop_ms,
            o.min_hz,
            o.max_hz
        )
    }

    /// Listens until `stop` (or, with `seconds`, that long after the first sound); each
    /// estimate is published and handed to `on_estimate`.
    pub fn serve(
        &mut self,
        stop: &AtomicBool,
        seconds: Option<f64>,
        mut on_estimate: impl FnMut(&PitchEstimateMsg),
    ) -> Result<ListenStats, Ros2Error> {
        let mut first_sound: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            if let (Some(s), Some(t)) = (seconds, first_sound)
                && t.elapsed().as_secs_f64() >= s
            {
                break;
            }
            while let Ok(Some((info, _))) = self.info.take() {
                self.take_info(&info)?;
            }
            let mut got = false;
            while self.detector.is_some()
                && let Ok(Some((chunk, _))) = self.audio.take()
            {
                got = true;
                first_sound.get_or_insert_with(Instant::now);
                self.take_chunk(&chunk, &mut on_estimate)?;
            }
            if !got {
                std::thread::sleep(StdDuration::from_millis(2));
            }
        }
        Ok(self.stats.clone())
    }

    fn take_info(&mut self, info: &AudioInfo) -> Result<(), Ros2Error> {
        if info.channels != 1 || info.coding_format != "wave" || info.sample_rate == 0 {
            return Err(Ros2Error::Robot(format!(
                "the sound on {} is {} channel(s), coded as {:?} at {} Hz: servoscore listens to mono raw PCM (wave)",
                self.options.audio_topic, info.channels, info.coding_format, info.sample_rate
            )));
        }
        let rate = f64::from(info.sample_rate);
        if self.detector.is_none() || rate != self.rate_hz {
            let settings =
                DetectorSettings::for_instrument(rate, self.options.min_hz, self.options.max_hz);
            self.detector = Some(
                PitchDetector::new(settings)
                    .map_err(|e| Ros2Error::Config(format!("the pitch detector: {e}")))?,
            );
            self.rate_hz = rate;
            self.buffer.clear();
            self.next = 0;
        }
        self.format = info.sample_format.clone();
        Ok(())
    }

    fn take_chunk(
        &mut self,
        chunk: &AudioDataStamped,
        on_estimate: &mut impl FnMut(&PitchEstimateMsg),
    ) -> Result<(), Ros2Error> {
        self.decoded.clear();
        msgs::decode_audio(&self.format, &chunk.audio.data, &mut self.decoded)
            .map_err(Ros2Error::Robot)?;
        self.stats.chunks += 1;
        self.stats.samples += self.decoded.len() as u64;
        self.stats.seconds += self.decoded.len() as f64 / self.rate_hz;
        let stamp = chunk.header.stamp.nanos();
        let sample_ns = 1e9 / self.rate_hz;
        if self.buffer.is_empty() {
            self.buffer_start_ns = stamp;
        } else {
            // Where this chunk should start if nothing was lost.
            let expected = self.buffer_start_ns + (self.buffer.len() as f64 * sample_ns) as i64;
            let jump_ms = (stamp - expected) as f64 * 1e-6;
            if jump_ms.abs() > 2.0 * sample_ns * 1e-6 + 0.5 {
                // A gap: start the analysis afresh from this chunk's own stamp.
                self.stats.discontinuities += 1;
                self.stats.largest_jump_ms = self.stats.largest_jump_ms.max(jump_ms.abs());
                self.buffer.clear();
                self.next = 0;
                self.buffer_start_ns = stamp;
            }
        }
        self.buffer.extend_from_slice(&self.decoded);
        let detector = self
            .detector
            .as_mut()
            .expect("taken only once a format is known");
        let (window, centre) = (detector.window(), detector.centre());
        let hop = ((self.options.hop_ms * 1e-3 * self.rate_hz).round() as usize).max(1);
        while self.next + window <= self.buffer.len() {
            let e = detector.estimate(&self.buffer[self.next..self.next + window]);
            let at_ns =
                self.buffer_start_ns + ((self.next + centre) as f64 * sample_ns).round() as i64;
            let message = PitchEstimateMsg {
                header: Header {
                    stamp: Time::from_nanos(at_ns),
                    frame_id: String::new(),
                },
                hz: e.hz,
                confidence: e.confidence,
            };
            self.pitch
                .publish(message.clone())
                .map_err(|e| Ros2Error::Dds {
                    domain: self.options.domain_id,
                    reason: format!("{}: {e:?}", self.options.pitch_topic),
                })?;
            self.stats.estimates += 1;
            if message.hz > 0.0 {
                self.stats.voiced += 1;
            }
            on_estimate(&message);
            self.next += hop;
        }
        // Keep what the next frames need; the buffer's start moves on with what is dropped.
        if self.next > 0 {
            let drop = self.next.min(self.buffer.len());
            self.buffer.drain(..drop);
            self.buffer_start_ns += (drop as f64 * sample_ns).round() as i64;
            self.next -= drop;
        }
        Ok(())
    }
}
