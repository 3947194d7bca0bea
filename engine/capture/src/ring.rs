//! The lock-free path from the audio callback to the reader: mono samples in an SPSC ring
//! (`rtrb`), one time mark per callback in a second one, and a counter of the samples dropped
//! when the reader was late (overruns). The callback side ([`Writer`]) neither locks nor
//! allocates; the reader side ([`Reader`]) puts silence where samples were dropped (so that
//! the sample count stays the stream's time line), resamples to the output rate and stamps each
//! chunk with the monotonic time of its first sample ([`StreamOrigin`]: from the sample count
//! and the callbacks' arrivals).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::clock::{Clock, StreamOrigin};
use crate::mix::ChannelPick;
use crate::resample::Resampler;

/// Time marks kept in flight (one per callback; a callback delivers 1–100 ms).
const MARKS: usize = 1024;

/// One callback's time mark.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mark {
    /// Stream index of the callback's first frame (dropped frames count: they happened).
    stream_index: u64,
    /// Samples in the ring before the callback's first one (dropped ones do not count).
    ring_index: u64,
    /// Frames the callback delivered (written or dropped).
    frames: u64,
    /// When the callback ran, ns on the capture's [`Clock`].
    arrival_ns: i64,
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
    /// Stream index of the next frame delivered.
    stream_index: u64,
    /// Samples written to the ring so far.
    ring_index: u64,
}

/// The reader's end: device-rate mono samples → output-rate chunks with their times.
pub struct Reader {
    samples: rtrb::Consumer<f32>,
    marks: rtrb::Consumer<Mark>,
    shared: Arc<Shared>,
    clock: Clock,
    device_rate: u32,
    latency_ns: i64,
    origin: StreamOrigin,
    resampler: Resampler,
    /// Samples read from the ring so far.
    ring_index: u64,
    /// Silence put in so far, for samples dropped here (stream index − ring index).
    filled: u64,
    /// Marks whose first sample has not been read yet.
    pending_marks: VecDeque<Mark>,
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
/// picked by `pick`, read out at `out_rate`; the chunks' times less `latency_ms`.
pub fn ring(
    capacity: usize,
    channels: u16,
    pick: ChannelPick,
    device_rate: u32,
    out_rate: u32,
    clock: Clock,
    latency_ms: f64,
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
            stream_index: 0,
            ring_index: 0,
        },
        Reader {
            samples: sc,
            marks: mc,
            shared,
            clock,
            device_rate,
            latency_ns: (latency_ms * 1e6).round() as i64,
            origin: StreamOrigin::new(device_rate),
            resampler: Resampler::new(device_rate, out_rate),
            ring_index: 0,
            filled: 0,
            pending_marks: VecDeque::with_capacity(MARKS),
            scratch: Vec::with_capacity(capacity),
        },
    )
}

impl Writer {
    /// Pushes one callback's interleaved frames; the callback ran at `arrival_ns` (on the
    /// capture's clock). What does not fit is dropped and counted; nothing here locks or
    /// allocates.
    pub fn push<T: Copy>(&mut self, data: &[T], arrival_ns: i64, to_f32: impl Fn(T) -> f32 + Copy) {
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
        // A full mark ring only loses this callback's mark: its bound on the time, and (when
        // it dropped samples too) where the silence goes, which the next mark then says.
        let _ = self.marks.push(Mark {
            stream_index: self.stream_index,
            ring_index: self.ring_index,
            frames: frames as u64,
            arrival_ns,
        });
        if n > 0
            && let Ok(chunk) = self.samples.write_chunk_uninit(n)
        {
            let written = chunk.fill_from_iter(self.pick.frames(data, self.channels, to_f32));
            self.ring_index += written as u64;
            self.shared
                .pushed
                .fetch_add(written as u64, Ordering::Relaxed);
        }
        self.stream_index += frames as u64;
    }
}

/// Appends `range` of the concatenation `a ++ b` to `out`.
fn extend_from_two(out: &mut Vec<f32>, a: &[f32], b: &[f32], range: std::ops::Range<usize>) {
    let split = a.len();
    out.extend_from_slice(&a[range.start.min(split)..range.end.min(split)]);
    out.extend_from_slice(&b[range.start.max(split) - split..range.end.max(split) - split]);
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
    /// was none. The chunk's time is that of its first sample. Dropped samples come out as
    /// silence, so the output's sample count keeps the stream's time.
    pub fn read(&mut self, out: &mut Vec<f32>) -> Option<ChunkInfo> {
        // The samples first, then the marks: the writer pushes a callback's mark before its
        // samples, so every sample counted here has its mark in the ring by now. (Marks first
        // let a callback land in between: its samples were read before its mark, which then
        // lay behind the reader — an overflow in a CI run.)
        let available = self.samples.slots();
        self.take_marks();
        self.take_samples(available);
        self.resample(out)
    }

    fn take_marks(&mut self) {
        while let Ok(m) = self.marks.pop() {
            self.origin.observe(m.arrival_ns, m.stream_index + m.frames);
            self.pending_marks.push_back(m);
        }
    }

    /// Moves `available` samples from the ring into `scratch`, with the silence the marks
    /// among them say was dropped.
    fn take_samples(&mut self, available: usize) {
        self.scratch.clear();
        if available > 0
            && let Ok(chunk) = self.samples.read_chunk(available)
        {
            let (a, b) = chunk.as_slices();
            let (start, end) = (self.ring_index, self.ring_index + available as u64);
            let mut at = 0usize;
            while let Some(m) = self.pending_marks.front().copied() {
                if m.ring_index > end {
                    break;
                }
                // A mark behind the reader (its samples already out): its silence goes here.
                let to = (m.ring_index.saturating_sub(start) as usize).max(at);
                extend_from_two(&mut self.scratch, a, b, at..to);
                at = to;
                let gap = (m.stream_index - m.ring_index).saturating_sub(self.filled);
                self.scratch.resize(self.scratch.len() + gap as usize, 0.0);
                self.filled += gap;
                self.pending_marks.pop_front();
            }
            extend_from_two(&mut self.scratch, a, b, at..available);
            chunk.commit_all();
            self.ring_index = end;
        }
    }

    fn resample(&mut self, out: &mut Vec<f32>) -> Option<ChunkInfo> {
        let first_index = self.resampler.next_output();
        let before = out.len();
        let n = self.resampler.process(&self.scratch, out);
        if n == 0 {
            out.truncate(before);
            return None;
        }
        let position = self.resampler.input_position(first_index);
        let start_ns = self
            .origin
            .time_of(position)
            .unwrap_or_else(|| self.clock.now_ns())
            - self.latency_ns;
        Some(ChunkInfo {
            len: n,
            start: self.clock.instant(start_ns),
            start_ns,
            first_index,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(x: f32) -> f32 {
        x
    }

    const MS: i64 = 1_000_000;

    /// `got` is `want`, ns, within the estimate's ageing (300 ppm of the arrivals' 40 ms).
    fn near(got: i64, want: i64) -> bool {
        (got - want).abs() <= 15_000
    }

    #[test]
    fn samples_and_times_come_through_in_order() {
        let clock = Clock::new();
        let (mut w, mut r) = ring(1000, 2, ChannelPick::Mix, 1000, 1000, clock, 0.0);
        // Two callbacks of 10 stereo frames at 1 kHz, each arriving 10 ms after its first
        // frame: sample 0 was at 5 ms.
        let a: Vec<f32> = (0..20).map(|i| (i / 2) as f32).collect();
        let b: Vec<f32> = (20..40).map(|i| (i / 2) as f32).collect();
        w.push(&a, 15 * MS, id);
        w.push(&b, 25 * MS, id);
        let mut out = Vec::new();
        let info = r.read(&mut out).unwrap();
        assert_eq!(out, (0..20).map(|i| i as f32).collect::<Vec<_>>());
        assert_eq!((info.len, info.first_index), (20, 0));
        assert!(near(info.start_ns, 5 * MS), "{}", info.start_ns);
        assert!(r.read(&mut out).is_none());
        // A late callback does not move the times: the sample count does.
        w.push(&[1.0f32; 4], 40 * MS, id);
        let info = r.read(&mut out).unwrap();
        assert_eq!((info.len, info.first_index), (2, 20));
        assert!(near(info.start_ns, 25 * MS), "{}", info.start_ns);
        assert_eq!(r.overruns(), 0);
    }

    /// A callback that lands between the reader's look at the marks and at the samples (the
    /// order read() had before): its samples go out before its mark comes in. That mark is
    /// behind the reader then; its silence still goes in, and nothing overflows.
    #[test]
    fn a_mark_that_comes_in_after_its_samples_keeps_the_count() {
        let (mut w, mut r) = ring(64, 1, ChannelPick::Mix, 1000, 1000, Clock::new(), 0.0);
        let block = [0.5f32; 10];
        w.push(&block, 10 * MS, id);
        r.take_marks();
        // The second callback dropped 4 frames before it (a full ring, as if): its mark says
        // so through the stream index.
        w.stream_index += 4;
        w.push(&block, 24 * MS, id);
        let available = r.samples.slots();
        r.take_samples(available);
        let mut out = Vec::new();
        assert_eq!(r.resample(&mut out).map(|i| i.len), Some(20));
        // The next read (the order read() uses: the samples counted before the marks are
        // taken) finds the second mark behind it: its 4 dropped frames come first, as silence,
        // then the third callback's samples.
        w.push(&block, 34 * MS, id);
        out.clear();
        let info = r.read(&mut out).unwrap();
        assert_eq!((info.len, info.first_index), (14, 20));
        assert_eq!(&out[..4], &[0.0; 4]);
        assert_eq!(&out[4..], &[0.5; 10]);
    }

    #[test]
    fn a_late_reader_loses_samples_they_are_counted_and_silence_keeps_their_place() {
        let (mut w, mut r) = ring(16, 1, ChannelPick::Mix, 1000, 1000, Clock::new(), 0.0);
        let block = [0.5f32; 10];
        w.push(&block, 10 * MS, id);
        w.push(&block, 20 * MS, id); // only 6 fit
        w.push(&block, 30 * MS, id); // none fit
        assert_eq!(r.overruns(), 14);
        assert_eq!(r.overrun_events(), 2);
        let mut out = Vec::new();
        let info = r.read(&mut out).unwrap();
        // 16 samples, then the 4 dropped before the third callback's mark as silence.
        assert_eq!(info.len, 20);
        assert!(near(info.start_ns, 0), "{}", info.start_ns);
        assert_eq!(&out[..16], &[0.5; 16]);
        assert_eq!(&out[16..], &[0.0; 4]);
        assert_eq!(r.received(), 16);
        // After the reader caught up the ring takes samples again; the third callback's 10
        // dropped samples come first, as silence, and the times stay on the count.
        w.push(&block, 40 * MS, id);
        out.clear();
        let info = r.read(&mut out).unwrap();
        assert_eq!(
            (info.len, info.start_ns, info.first_index),
            (20, 20 * MS, 20)
        );
        assert_eq!(&out[..10], &[0.0; 10]);
        assert_eq!(&out[10..], &[0.5; 10]);
        assert_eq!(r.overruns(), 14);
    }

    #[test]
    fn resampled_chunks_carry_the_time_of_their_first_sample() {
        let (mut w, mut r) = ring(
            100_000,
            1,
            ChannelPick::Mix,
            48_000,
            44_100,
            Clock::new(),
            0.0,
        );
        let block = vec![0.0f32; 480]; // 10 ms
        let mut out = Vec::new();
        let mut expected_first = 0u64;
        for k in 0..50i64 {
            // Each callback arrives 10 ms after its first sample, some 3 ms later still.
            let late = if k % 3 == 0 { 0 } else { 3 * MS };
            w.push(&block, 1_000_000_000 + (k + 1) * 10 * MS + late, id);
            if let Some(info) = r.read(&mut out) {
                assert_eq!(info.first_index, expected_first);
                // Output sample n is at n/44100 s after the first input sample.
                let ideal = 1_000_000_000.0 + info.first_index as f64 * 1e9 / 44_100.0;
                // Within the ageing: 300 ppm of the half second.
                assert!(
                    (info.start_ns as f64 - ideal).abs() <= 160_000.0,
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
    fn the_input_latency_is_taken_off_every_time() {
        let (mut w, mut r) = ring(
            1000,
            1,
            ChannelPick::Channel(0),
            1000,
            1000,
            Clock::new(),
            3.5,
        );
        let mut out = Vec::new();
        w.push(&[0.0f32; 10], 110 * MS, id);
        let t = r.read(&mut out).unwrap().start_ns;
        assert!(near(t, 100 * MS - 3_500_000), "{t}");
        w.push(&[0.0f32; 10], 120 * MS, id);
        let t = r.read(&mut out).unwrap().start_ns;
        assert!(near(t, 110 * MS - 3_500_000), "{t}");
    }
}
