//! Importing a generated 1,000,000-note file: reading (container, events, tempo map, pairing)
//! and reducing it to a melody (part choice and skyline).
//!
//! `cargo bench -p servoscore-midi`. The file (6 MB, 17 tracks): a conductor track with 976
//! tempo changes (one every 64 notes) and 16 tracks of 62,500 notes each, on channels 1–16
//! less 10, with running status, velocity-0 note-offs and overlapping notes. The goals
//! (issue 17): read + reduce ≤ 100 ms, peak memory under 100 MiB; the peak of the heap while
//! reading and reducing is printed before the timings (a counting allocator, which costs the
//! timings nothing measurable: the reader allocates a few hundred times).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_midi::{ReadOptions, ReduceOptions, read, reduce::reduce};

/// The system allocator, counting the bytes in use and their peak.
struct Counting;

static IN_USE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is passed on to the system allocator unchanged; only counters are added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = IN_USE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size > layout.size() {
                let grown = new_size - layout.size();
                let now = IN_USE.fetch_add(grown, Ordering::Relaxed) + grown;
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                IN_USE.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const MIB: f64 = 1024.0 * 1024.0;

const TRACKS: u64 = 16;
const NOTES_PER_TRACK: u64 = 62_500;

fn million_note_file() -> Vec<u8> {
    servoscore_midi::build::benchmark_file(TRACKS, NOTES_PER_TRACK)
}

fn bench(c: &mut Criterion) {
    let bytes = million_note_file();
    // The heap's peak while reading and reducing, above what was in use before (the file).
    let before = IN_USE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let song = read(&bytes, &ReadOptions::default()).expect("the generated file reads");
    let read_peak = PEAK.load(Ordering::Relaxed) - before;
    let melody = reduce(&song, &ReduceOptions::default()).expect("a melody");
    let peak = PEAK.load(Ordering::Relaxed) - before;
    let song_bytes = IN_USE.load(Ordering::Relaxed) - before;
    assert_eq!(song.notes.len(), (TRACKS * NOTES_PER_TRACK) as usize);
    eprintln!(
        "generated file: {} bytes, {} tracks, {} notes, {} tempo changes; melody {} notes",
        bytes.len(),
        song.tracks.len(),
        song.notes.len(),
        song.tempo.changes().count(),
        melody.notes.len()
    );
    eprintln!(
        "heap peak above the file: read {:.1} MiB, read + reduce {:.1} MiB (the song and melody \
         kept: {:.1} MiB); with the file: {:.1} MiB",
        read_peak as f64 / MIB,
        peak as f64 / MIB,
        song_bytes as f64 / MIB,
        (peak + bytes.len()) as f64 / MIB
    );
    drop(melody);
    drop(song);
    let mut group = c.benchmark_group("import 1,000,000 notes");
    group.sample_size(10);
    group.bench_function("read", |b| {
        b.iter(|| read(&bytes, &ReadOptions::default()).unwrap())
    });
    group.bench_function("read + reduce", |b| {
        b.iter(|| {
            let song = read(&bytes, &ReadOptions::default()).unwrap();
            reduce(&song, &ReduceOptions::default()).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
