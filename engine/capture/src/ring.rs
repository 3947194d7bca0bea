//! The lock-free path from the audio callback to the reader: mono samples in an SPSC ring
//! (`rtrb`), one time mark per callback in a second one, and a counter of the samples dropped
//! when the reader was late (overruns). The callback side ([`Writer`]) neither locks nor
//! allocates; the reader side ([`Reader`]) resamples to the output rate and stamps each chunk
//! with the monotonic time of its first sample.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::clock::Clock;
use crate::mix::ChannelPick;
use crate::resample::Resampler;

/// Time marks kept in flight (one per callback; a callback delivers 1–100 ms).
const MARKS: usize = 1024;

/// One callback's time mark: the stream index of the first sample it pushed and that sample's
/// time, ns on the capture's [`Clock`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mark {
    index: u64,
    time_ns: i64,
}

/// What both sides share.
#[derive(Debug, Default)]
struct Shared {
    /// Samples dropped because the ring was full (the reader was late).
    overruns: AtomicU64,
    /// Overrun events (callbacks that dropped at least one sample).
    overrun_events: AtomicU64,
    /// Samples pushed.
    pushed: AtomicU64,
}

/// The callback's end.
pub struct Writer {
    samples: rtrb::Producer<f32>,
    marks: rtrb::Producer<Mark>,
    shared: Arc<Shared>,
    pick: ChannelPick,
    channels: u16,
    /// Stream index of the next sample pushed.
    index: u64,
}

/// The reader's end: device-rate mono samples → output-rate chunks with their times.
pub struct Reader {
    samples: rtrb::Consumer<f32>,
    marks: rtrb::Consumer<Mark>,
    shared: Arc<Shared>,
    clock: Clock,
    device_rate: u32,
    resampler: Resampler,
    /// Stream index of the next sample read from the ring.
    index: u64,
    /// Marks read, oldest first (only those still needed).
    pending_marks: std::collections::VecDeque<Mark>,
    /// The device-rate samples of the current read.
    scratch: Vec<f32>,
}

/// A read's result: where its samples start in time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkInfo {
    /// Samples appended.
    pub len: usize,
    /// The monotonic time of the first appended sample (latency correction applied).
    pub start: Instant,
    /// The same as ns on the capture's clock (see [`Reader::clock`]).
    pub start_ns: i64,
    /// Index of the first appended sample in the output stream (at the output rate).
    pub first_index: u64,
}

/// A ring for `capacity` device-rate mono samples, from `channels`-channel frames mixed or
/// picked by `pick`, read out at `out_rate`.
pub fn ring(
    capacity: usize,
    channels: u16,
    pick: ChannelPick,
    device_rate: u32,
    out_rate: u32,
    clock: Clock,
) -> (Writer, Reader) {
    let (sp, sc) = rtrb::RingBuffer::new(capacity.max(1));
    let (mp, mc) = rtrb::RingBuffer::new(MARKS);
    let shared = Arc::new(Shared::default());
    (
        Writer {
            samples: sp,
            marks: mp,
            shared: shared.clone(),
            pick,
            channels,
            index: 0,
        },
        Reader {
            samples: sc,
            marks: mc,
            shared,
            clock,
            device_rate,
            resampler: Resampler::new(device_rate, out_rate),
            index: 0,
            pending_marks: std::collections::VecDeque::with_capacity(MARKS),
            scratch: Vec::with_capacity(capacity),
        },
    )
}

impl Writer {
    /// Pushes one callback's interleaved frames, whose first frame was captured at
    /// `first_ns` (on the capture's clock). What does not fit is dropped and counted; nothing
    /// here locks or allocates.
    pub fn push<T: Copy>(&mut self, data: &[T], first_ns: i64, to_f32: impl Fn(T) -> f32 + Copy) {
        let frames = data.len() / usize::from(self.channels.max(1));
        if frames == 0 {
            return;
        }
        let room = self.samples.slots();
        let n = frames.min(room);
        if n < frames {
            self.shared
                .overruns
                .fetch_add((frames - n) as u64, Ordering::Relaxed);
            self.shared.overrun_events.fetch_add(1, Ordering::Relaxed);
        }
        if n == 0 {
            return;
        }
        // A full mark ring only loses this callback's mark: the reader extrapolates from the
        // previous one.
        let _ = self.marks.push(Mark {
            index: self.index,
            time_ns: first_ns,
        });
        if let Ok(chunk) = self.samples.write_chunk_uninit(n) {
            let written = chunk.fill_from_iter(self.pick.frames(data, self.channels, to_f32));
            self.index += written as u64;
            self.shared
                .pushed
                .fetch_add(written as u64, Ordering::Relaxed);
        }
    }
}

impl Reader {
    /// The clock the times are on.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// The output rate, Hz.
    pub fn rate(&self) -> u32 {
        self.resampler.out_rate()
    }

    /// The device's rate, Hz.
    pub fn device_rate(&self) -> u32 {
        self.device_rate
    }

    /// Samples dropped so far because the reader was late.
    pub fn overruns(&self) -> u64 {
        self.shared.overruns.load(Ordering::Relaxed)
    }

    /// Callbacks that dropped samples so far.
    pub fn overrun_events(&self) -> u64 {
        self.shared.overrun_events.load(Ordering::Relaxed)
    }

    /// Device samples received so far (dropped ones not included).
    pub fn received(&self) -> u64 {
        self.shared.pushed.load(Ordering::Relaxed)
    }

    /// Appends every sample available now, at the output rate, to `out`; `None` when there
    /// was none. The chunk's time is that of its first sample.
    pub fn read(&mut self, out: &mut Vec<f32>) -> Option<ChunkInfo> {
        while let Ok(m) = self.marks.pop() {
            self.pending_marks.push_back(m);
        }
        let available = self.samples.slots();
        self.scratch.clear();
        if available > 0
            && let Ok(chunk) = self.samples.read_chunk(available)
        {
            let (a, b) = chunk.as_slices();
            self.scratch.extend_from_slice(a);
            self.scratch.extend_from_slice(b);
            chunk.commit_all();
        }
        self.index += self.scratch.len() as u64;
        let first_index = self.resampler.next_output();
        let before = out.len();
        let n = self.resampler.process(&self.scratch, out);
        if n == 0 {
            out.truncate(before);
            return None;
        }
        let position = self.resampler.input_position(first_index);
        let start_ns = self.time_of(position);
        // Marks before the one that covers the next output are no longer needed.
        let next_position = self.resampler.input_position(self.resampler.next_output());
        while self.pending_marks.len() > 1 && (self.pending_marks[1].index as f64) <= next_position
        {
            self.pending_marks.pop_front();
        }
        Some(ChunkInfo {
            len: n,
            start: self.clock.instant(start_ns),
            start_ns,
            first_index,
        })
    }

    /// The time of device stream position `position` (fractional samples): from the last mark at
    /// or before it, at the device rate.
    fn time_of(&self, position: f64) -> i64 {
        let mark = self
            .pending_marks
            .iter()
            .rev()
            .find(|m| m.index as f64 <= position)
            .or(self.pending_marks.front());
        match mark {
            Some(m) => {
                m.time_ns
                    + ((position - m.index as f64) * 1e9 / f64::from(self.device_rate)).round()
                        as i64
            }
            None => self.clock.now_ns(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(x: f32) -> f32 {
        x
    }

    #[test]
    fn samples_and_times_come_through_in_order() {
        let clock = Clock::new();
        let (mut w, mut r) = ring(1000, 2, ChannelPick::Mix, 1000, 1000, clock);
        // Two callbacks of 10 stereo frames at 1 kHz: 10 ms apart.
        let a: Vec<f32> = (0..20).map(|i| (i / 2) as f32).collect();
        let b: Vec<f32> = (20..40).map(|i| (i / 2) as f32).collect();
        w.push(&a, 5_000_000, id);
        w.push(&b, 15_000_000, id);
        let mut out = Vec::new();
        let info = r.read(&mut out).unwrap();
        assert_eq!(out, (0..20).map(|i| i as f32).collect::<Vec<_>>());
        assert_eq!(
            (info.len, info.start_ns, info.first_index),
            (20, 5_000_000, 0)
        );
        assert!(r.read(&mut out).is_none());
        let c = vec![1.0f32; 4];
        w.push(&c, 25_000_000, id);
        let info = r.read(&mut out).unwrap();
        assert_eq!(
            (info.len, info.start_ns, info.first_index),
            (2, 25_000_000, 20)
        );
        assert_eq!(r.overruns(), 0);
    }

    #[test]
    fn a_late_reader_loses_samples_and_they_are_counted() {
        let (mut w, mut r) = ring(16, 1, ChannelPick::Mix, 1000, 1000, Clock::new());
        let block = [0.5f32; 10];
        w.push(&block, 0, id);
        w.push(&block, 10_000_000, id); // only 6 fit
        w.push(&block, 20_000_000, id); // none fit
        assert_eq!(r.overruns(), 14);
        assert_eq!(r.overrun_events(), 2);
        let mut out = Vec::new();
        let info = r.read(&mut out).unwrap();
        assert_eq!(info.len, 16);
        assert_eq!(r.received(), 16);
        // After the reader caught up, the ring takes samples again, with their own time.
        w.push(&block, 30_000_000, id);
        let info = r.read(&mut out).unwrap();
        assert_eq!((info.len, info.start_ns), (10, 30_000_000));
        assert_eq!(r.overruns(), 14);
    }

    #[test]
    fn resampled_chunks_carry_the_time_of_their_first_sample() {
        let (mut w, mut r) = ring(100_000, 1, ChannelPick::Mix, 48_000, 44_100, Clock::new());
        let block = vec![0.0f32; 480]; // 10 ms
        let mut out = Vec::new();
        let mut expected_first = 0u64;
        for k in 0..50i64 {
            w.push(&block, 1_000_000_000 + k * 10_000_000, id);
            if let Some(info) = r.read(&mut out) {
                assert_eq!(info.first_index, expected_first);
                // Output sample n is at n/44100 s after the first input sample.
                let ideal = 1_000_000_000.0 + info.first_index as f64 * 1e9 / 44_100.0;
                assert!(
                    (info.start_ns as f64 - ideal).abs() <= 1.0,
                    "{} vs {ideal}",
                    info.start_ns
                );
                expected_first += info.len as u64;
            }
        }
        assert_eq!(out.len() as u64, expected_first);
        assert!(out.len() > 44_100 * 49 / 100, "{}", out.len());
    }

    #[test]
    fn times_follow_the_marks_across_a_gap() {
        // A callback arriving late (a gap in time: samples were lost upstream) restarts the
        // times from its own mark.
        let (mut w, mut r) = ring(1000, 1, ChannelPick::Channel(0), 1000, 1000, Clock::new());
        let mut out = Vec::new();
        w.push(&[0.0f32; 10], 0, id);
        assert_eq!(r.read(&mut out).unwrap().start_ns, 0);
        w.push(&[0.0f32; 10], 500_000_000, id);
        assert_eq!(r.read(&mut out).unwrap().start_ns, 500_000_000);
        // Two callbacks read at once: the chunk starts at the first one's time.
        w.push(&[0.0f32; 10], 510_000_000, id);
        w.push(&[0.0f32; 10], 520_000_000, id);
        let info = r.read(&mut out).unwrap();
        assert_eq!((info.len, info.start_ns), (20, 510_000_000));
    }
}
