//! Importing a generated 1,000,000-note file: reading (container, events, tempo map, pairing)
//! and reducing it to a melody (part choice and skyline).
//!
//! `cargo bench -p servoscore-midi`. The file: 16 tracks of 62,500 notes each, on channels 1–16
//! less 10, with running status, velocity-0 note-offs, overlapping notes and a tempo change
//! every 64 notes in the conductor track.

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_midi::build::{FileBuilder, TrackBuilder};
use servoscore_midi::{ReadOptions, ReduceOptions, read, reduce::reduce};

const TRACKS: u64 = 16;
const NOTES_PER_TRACK: u64 = 62_500;

fn million_note_file() -> Vec<u8> {
    let mut conductor = TrackBuilder::new();
    for i in 0..NOTES_PER_TRACK / 64 {
        conductor
            .at(i * 64 * 120)
            .tempo(400_000 + (i as u32 % 9) * 25_000);
    }
    let mut file = FileBuilder::new(1, 480).track(conductor);
    for t in 0..TRACKS {
        let channel = [0u8, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 0][t as usize];
        let mut track = TrackBuilder::new();
        track.running_status(true);
        // Each note lasts 180 ticks and starts every 120: always two sounding.
        let mut offs: std::collections::VecDeque<(u64, u8)> = Default::default();
        for i in 0..NOTES_PER_TRACK {
            let at = i * 120;
            while let Some(&(end, key)) = offs.front() {
                if end > at {
                    break;
                }
                track.at(end).note_on(channel, key, 0);
                offs.pop_front();
            }
            let key = 40 + ((i * 7 + t * 3) % 48) as u8;
            track.at(at).note_on(channel, key, 64 + (i % 60) as u8);
            offs.push_back((at + 180, key));
        }
        for (end, key) in offs {
            track.at(end).note_on(channel, key, 0);
        }
        file = file.track(track);
    }
    file.build()
}

fn bench(c: &mut Criterion) {
    let bytes = million_note_file();
    let song = read(&bytes, &ReadOptions::default()).expect("the generated file reads");
    assert_eq!(song.notes.len(), (TRACKS * NOTES_PER_TRACK) as usize);
    eprintln!(
        "generated file: {} bytes, {} notes, {} tempo changes",
        bytes.len(),
        song.notes.len(),
        song.tempo.changes().count()
    );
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
