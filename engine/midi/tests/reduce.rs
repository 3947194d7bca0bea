//! Choosing the melody, the skyline, transposition, and writing files back.

use servoscore_midi::build::{FileBuilder, TrackBuilder};
use servoscore_midi::reduce::{self, describe_part};
use servoscore_midi::song::BendPoint;
use servoscore_midi::timing::TempoChange;
use servoscore_midi::write::{ExportNote, ExportSong};
use servoscore_midi::{
    MidiError, Priority, ReadOptions, ReduceOptions, Song, Transpose, WarningKind, read,
};

fn song(bytes: &[u8]) -> Song {
    read(bytes, &ReadOptions::default()).unwrap()
}

/// Track 1 "Piano chords" (channel 1, triads, middle register), track 2 "Lead" (channel 2,
/// a line with one chord), and drums on channel 10 (high notes, to tempt the heuristics).
fn band() -> Vec<u8> {
    let mut chords = TrackBuilder::new();
    chords.track_name("Piano chords");
    for bar in 0..4u64 {
        let t = bar * 1920;
        for key in [48u8, 52, 55] {
            chords.at(t).note_on(0, key, 70);
        }
        for key in [48u8, 52, 55] {
            chords.at(t + 1920).note_off(0, key);
        }
    }
    let mut lead = TrackBuilder::new();
    lead.track_name("Lead");
    for (i, key) in [72u8, 74, 76, 77, 79, 77, 76, 74].iter().enumerate() {
        let t = i as u64 * 960;
        lead.at(t).note_on(1, *key, 100);
        if i == 4 {
            lead.note_on(1, 67, 100);
        }
        lead.at(t + 960).note_off(1, *key);
        if i == 4 {
            lead.note_off(1, 67);
        }
    }
    let mut drums = TrackBuilder::new();
    for i in 0..32u64 {
        drums
            .at(i * 240)
            .note_on(9, 81, 100)
            .at(i * 240 + 60)
            .note_off(9, 81);
    }
    FileBuilder::new(1, 480)
        .track(chords)
        .track(lead)
        .track(drums)
        .build()
}

#[test]
fn the_lead_is_chosen_drums_are_left_out_and_the_choice_can_be_overridden() {
    let s = song(&band());
    let m = reduce::reduce(&s, &ReduceOptions::default()).unwrap();
    assert_eq!(m.chosen, vec![(1, 1)]);
    assert_eq!(m.notes.len(), 8);
    assert_eq!(m.source_notes, 9);
    assert_eq!((m.dropped, m.shortened), (1, 0));
    assert_eq!(m.notes[4].key, 79, "the highest of the chord");
    assert!(describe_part(&m.parts[0]).starts_with("track 2 \"Lead\" channel 2: 9 notes"));

    let chords = reduce::reduce(
        &s,
        &ReduceOptions {
            track: Some(1),
            priority: Priority::Lowest,
            ..ReduceOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        chords.notes.iter().map(|n| n.key).collect::<Vec<_>>(),
        vec![48; 4]
    );
    assert_eq!(chords.dropped, 8);

    let drums = reduce::reduce(
        &s,
        &ReduceOptions {
            channel: Some(10),
            ..ReduceOptions::default()
        },
    )
    .unwrap();
    assert_eq!(drums.notes.len(), 32);

    let err = reduce::reduce(
        &s,
        &ReduceOptions {
            track: Some(1),
            channel: Some(2),
            ..ReduceOptions::default()
        },
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("track 1 has no notes on channel 2"), "{text}");
    assert!(text.contains("track 3 channel 10 (drums)"), "{text}");
    assert_eq!(
        reduce::reduce(
            &s,
            &ReduceOptions {
                track: Some(9),
                ..ReduceOptions::default()
            }
        )
        .unwrap_err(),
        MidiError::NoSuchTrack {
            requested: 9,
            count: 3
        }
    );
    assert_eq!(
        reduce::reduce(
            &s,
            &ReduceOptions {
                channel: Some(17),
                ..ReduceOptions::default()
            }
        )
        .unwrap_err(),
        MidiError::NoSuchChannel(17)
    );
}

#[test]
fn without_a_name_the_higher_less_polyphonic_part_wins() {
    let mut low = TrackBuilder::new();
    let mut high = TrackBuilder::new();
    for i in 0..8u64 {
        low.at(i * 480).note_on(0, 45, 80).note_on(0, 52, 80);
        low.at(i * 480 + 480).note_off(0, 45).note_off(0, 52);
        high.at(i * 480).note_on(1, 70 + i as u8, 80);
        high.at(i * 480 + 480).note_off(1, 70 + i as u8);
    }
    let s = song(&FileBuilder::new(1, 480).track(low).track(high).build());
    let m = reduce::reduce(&s, &ReduceOptions::default()).unwrap();
    assert_eq!(m.chosen, vec![(1, 1)]);
    assert!(m.parts[1].polyphony > 0.99);
}

#[test]
fn transpose_auto_moves_by_octaves_and_reports_what_still_does_not_fit() {
    let mut t = TrackBuilder::new();
    for (i, key) in [36u8, 37, 43, 48].iter().enumerate() {
        t.at(i as u64 * 480)
            .note_on(0, *key, 80)
            .at(i as u64 * 480 + 480)
            .note_off(0, *key);
    }
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    let range = Some((50.0, 86.0));
    let m = reduce::reduce(
        &s,
        &ReduceOptions {
            transpose: Transpose::Auto,
            range,
            ..ReduceOptions::default()
        },
    )
    .unwrap();
    assert_eq!(m.transposed_by, 24);
    assert!(m.warnings.is_empty());

    let m = reduce::reduce(
        &s,
        &ReduceOptions {
            transpose: Transpose::Semitones(12),
            range,
            ..ReduceOptions::default()
        },
    )
    .unwrap();
    assert_eq!(m.notes[0].key, 48);
    let out: Vec<String> = m.warnings.iter().map(|w| w.to_string()).collect();
    assert_eq!(m.warnings.len(), 2, "{out:?}");
    assert_eq!(m.warnings[0].kind, WarningKind::OutOfRange);
    assert!(
        out[0].contains("0.000 s") && out[0].contains("C3") && out[0].contains("+12"),
        "{out:?}"
    );
    assert!(
        out[1].contains("0.500 s") && out[1].contains("C#3"),
        "{out:?}"
    );
}

#[test]
fn written_files_read_back_as_written() {
    let notes = vec![
        ExportNote {
            start: 0,
            end: 480,
            key: 60,
            velocity: 80,
            bend: Vec::new(),
        },
        ExportNote {
            start: 480,
            end: 1440,
            key: 64,
            velocity: 100,
            bend: vec![
                BendPoint {
                    tick: 480,
                    semitones: 0.15,
                },
                BendPoint {
                    tick: 960,
                    semitones: 7.0,
                },
            ],
        },
        ExportNote {
            start: 1440,
            end: 1920,
            key: 62,
            velocity: 30,
            bend: Vec::new(),
        },
    ];
    let bytes = servoscore_midi::write::write(&ExportSong {
        ticks_per_quarter: 480,
        tempo: vec![
            TempoChange {
                tick: 0,
                micros_per_quarter: 600_000,
            },
            TempoChange {
                tick: 960,
                micros_per_quarter: 400_000,
            },
        ],
        title: Some("Song".into()),
        melody_name: Some("Melody".into()),
        notes: notes.clone(),
        ..ExportSong::default()
    });
    let s = song(&bytes);
    assert_eq!(s.format, 1);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    assert_eq!(s.track_name(0), Some("Song"));
    assert_eq!(s.tempo.micros(1440), 960 / 480 * 600_000 + 400_000);
    assert_eq!(s.notes.len(), 3);
    for (got, want) in s.notes.iter().zip(&notes) {
        assert_eq!(
            (got.key, got.start, got.end, got.velocity),
            (want.key, want.start, want.end, want.velocity)
        );
    }
    // The bend range is 7 semitones: steps of 7/8192 semitone.
    let bend = &s.notes[1].bend;
    assert_eq!(bend.len(), 2);
    assert!((bend[0].semitones - 0.15).abs() < 0.001, "{bend:?}");
    assert!((bend[1].semitones - 7.0).abs() < 0.001, "{bend:?}");
    assert!(s.notes[2].bend.iter().all(|b| b.semitones == 0.0));
}

/// Item 7 of issue 17: four voices merged into one track (a chorale), soprano and alto on a
/// unison: the skyline keeps the longer note (the soprano's), whatever its channel or track.
#[test]
fn a_unison_starting_together_goes_to_the_longer_note() {
    for (soprano, alto) in [(1u8, 0u8), (0, 1)] {
        let mut t = TrackBuilder::new();
        // Soprano E4 held for a half note; the alto's short E4, then its C4 under it.
        t.note_on(alto, 64, 70)
            .note_on(soprano, 64, 90)
            .at(480)
            .note_off(alto, 64)
            .note_on(alto, 60, 70)
            .at(960)
            .note_off(soprano, 64)
            .note_off(alto, 60)
            .note_on(soprano, 65, 90)
            .at(1440)
            .note_off(soprano, 65);
        let s = song(&FileBuilder::new(0, 480).track(t).build());
        let m = reduce::reduce(
            &s,
            &ReduceOptions {
                track: Some(1),
                ..ReduceOptions::default()
            },
        )
        .unwrap();
        let got: Vec<(i32, u64, u64, u8)> = m
            .notes
            .iter()
            .map(|n| (n.key, n.start, n.end, n.channel))
            .collect();
        assert_eq!(
            got,
            vec![(64, 0, 960, soprano), (65, 960, 1440, soprano)],
            "soprano on channel {}",
            soprano + 1
        );
        assert_eq!((m.dropped, m.shortened), (2, 0));
    }
    // Across tracks: the soprano in the earlier track wins the unison (the later track's
    // note did).
    let mut alto = TrackBuilder::new();
    alto.note_on(0, 64, 70)
        .at(480)
        .note_off(0, 64)
        .note_on(0, 60, 70)
        .at(960)
        .note_off(0, 60);
    let mut soprano = TrackBuilder::new();
    soprano.note_on(0, 64, 90).at(960).note_off(0, 64);
    let s = song(&FileBuilder::new(1, 480).track(soprano).track(alto).build());
    let m = reduce::reduce(
        &s,
        &ReduceOptions {
            channel: Some(1),
            ..ReduceOptions::default()
        },
    )
    .unwrap();
    let got: Vec<(i32, u64, u64, usize)> = m
        .notes
        .iter()
        .map(|n| (n.key, n.start, n.end, n.track))
        .collect();
    assert_eq!(got, vec![(64, 0, 960, 0)]);
}
