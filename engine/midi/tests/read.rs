//! Reading: every format, division, quirk and damage, on files built here byte by byte.

use servoscore_midi::build::{DeclaredLength, FileBuilder, TrackBuilder};
use servoscore_midi::song::BendPoint;
use servoscore_midi::timing::{Division, Fps};
use servoscore_midi::{MidiError, ReadOptions, Song, WarningKind, read};

fn song(bytes: &[u8]) -> Song {
    read(bytes, &ReadOptions::default()).unwrap_or_else(|e| panic!("unreadable: {e}"))
}

/// (key, start, end) of every note.
fn spans(song: &Song) -> Vec<(u8, u64, u64)> {
    song.notes.iter().map(|n| (n.key, n.start, n.end)).collect()
}

fn kinds(song: &Song) -> Vec<WarningKind> {
    song.warnings.iter().map(|w| w.kind).collect()
}

/// Eight quarter notes C D E F G A B C on channel 1 at 480 ticks per quarter.
fn scale(track: &mut TrackBuilder) -> &mut TrackBuilder {
    for (i, key) in [60u8, 62, 64, 65, 67, 69, 71, 72].iter().enumerate() {
        let t = i as u64 * 480;
        track
            .at(t)
            .note_on(0, *key, 90)
            .at(t + 480)
            .note_off(0, *key);
    }
    track
}

fn scale_spans() -> Vec<(u8, u64, u64)> {
    [60u8, 62, 64, 65, 67, 69, 71, 72]
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, i as u64 * 480, i as u64 * 480 + 480))
        .collect()
}

#[test]
fn format_0_with_running_status_velocity_0_offs_and_no_end_of_track() {
    let mut t = TrackBuilder::new();
    t.running_status(true).without_end_of_track();
    for (i, key) in [60u8, 62, 64, 65, 67, 69, 71, 72].iter().enumerate() {
        let at = i as u64 * 480;
        t.at(at)
            .note_on(0, *key, 90)
            .at(at + 480)
            .note_on(0, *key, 0);
    }
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), scale_spans());
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    assert_eq!(s.format, 0);
    assert_eq!(s.tempo.micros(480), 500_000, "120 bpm when nothing is said");
}

#[test]
fn format_1_merges_tempo_from_every_track_and_warns_outside_the_first() {
    let mut conductor = TrackBuilder::new();
    conductor
        .tempo(1_000_000)
        .time_signature(3, 2)
        .key_signature(-2, false);
    let mut melody = TrackBuilder::new();
    melody.track_name("Melody");
    scale(&mut melody);
    let mut late_tempo = TrackBuilder::new();
    late_tempo.at(960).tempo(250_000);
    let s = song(
        &FileBuilder::new(1, 480)
            .track(conductor)
            .track(melody)
            .track(late_tempo)
            .build(),
    );
    assert_eq!(s.notes.len(), 8);
    // 960 ticks at 1 s per quarter, then 250 ms per quarter.
    assert_eq!(s.tempo.micros(960), 2_000_000);
    assert_eq!(s.tempo.micros(1440), 2_250_000);
    assert_eq!(kinds(&s), vec![WarningKind::TempoOutsideFirstTrack]);
    assert_eq!(s.warnings[0].track, Some(2));
    assert!(s.warnings[0].to_string().starts_with("track 3, byte"));
    assert_eq!(s.time_signatures[0].numerator, 3);
    assert_eq!(s.time_signatures[0].denominator, 4);
    assert_eq!(s.key_signatures[0].sharps, -2);
    assert_eq!(s.track_name(1), Some("Melody"));
}

#[test]
fn format_2_reads_one_sequence_of_the_users_choice() {
    let mut first = TrackBuilder::new();
    first.tempo(400_000).track_name("empty");
    let mut second = TrackBuilder::new();
    second.tempo(1_000_000);
    scale(&mut second);
    let mut third = TrackBuilder::new();
    third.note_on(0, 50, 80).at(100).note_off(0, 50);
    let bytes = FileBuilder::new(2, 480)
        .track(first)
        .track(second)
        .track(third)
        .build();
    let s = song(&bytes);
    assert_eq!(s.sequence, Some(1), "the first sequence with notes");
    assert_eq!(s.sequences, 3);
    assert_eq!(spans(&s), scale_spans());
    // Each sequence has its own tempo: the first track's 400 000 is not used.
    assert_eq!(s.tempo.micros(480), 1_000_000);
    assert_eq!(kinds(&s), vec![WarningKind::OtherSequences]);
    assert!(s.warnings[0].message.contains("--sequence"));

    let third = read(
        &bytes,
        &ReadOptions {
            sequence: Some(3),
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(spans(&third), vec![(50, 0, 100)]);
    assert_eq!(third.tempo.micros(480), 500_000);

    let err = read(
        &bytes,
        &ReadOptions {
            sequence: Some(4),
            ..ReadOptions::default()
        },
    )
    .unwrap_err();
    assert_eq!(
        err,
        MidiError::NoSuchSequence {
            requested: 4,
            count: 3
        }
    );
}

#[test]
fn rmid_files_are_unwrapped_and_offsets_count_the_wrapper() {
    let mut t = TrackBuilder::new();
    scale(&mut t);
    t.at(4000).note_on(0, 40, 1).at(4100).end_of_track();
    let plain = song(&FileBuilder::new(0, 480).track_ref(&t).build());
    let wrapped = song(&FileBuilder::new(0, 480).track_ref(&t).rmid().build());
    assert!(wrapped.rmid);
    assert_eq!(spans(&plain), spans(&wrapped));
    let offset = |s: &Song| {
        s.warnings
            .iter()
            .find(|w| w.kind == WarningKind::HangingNote)
            .and_then(|w| w.offset)
            .unwrap()
    };
    assert_eq!(offset(&wrapped), offset(&plain) + 20);
}

#[test]
fn smpte_divisions_including_29_97() {
    let mut t = TrackBuilder::new();
    // A tempo event means nothing in SMPTE time.
    t.tempo(100_000).note_on(0, 60, 90).at(1000).note_off(0, 60);
    let s = song(&FileBuilder::smpte(0, 25, 40).track_ref(&t).build());
    assert_eq!(
        s.division,
        Division::Smpte {
            fps: Fps::Fps25,
            subframes: 40
        }
    );
    assert_eq!(s.tempo.micros(1000), 1_000_000, "25 × 40 ticks a second");

    let s = song(&FileBuilder::smpte(0, 29, 100).track_ref(&t).build());
    // 1000 ticks = 10 frames at 30000/1001 fps = 0.3336667 s.
    assert_eq!(s.tempo.micros(1000), 333_667);
    assert_eq!(s.tempo.micros(3000), 1_001_000);
}

#[test]
fn division_zero_and_non_midi_are_errors() {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90).at(10).note_off(0, 60);
    let err = read(
        &FileBuilder::new(0, 0).track(t).build(),
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert_eq!(err, MidiError::ZeroDivision);
    assert!(err.to_string().contains("time division of 0"));
    let err = read(b"RIFX....", &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, MidiError::NotMidi { .. }), "{err}");
    let err = read(b"", &ReadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("empty"), "{err}");
    let err = read(b"MThd\0\0\0\x06\0\0\0\x01\x01\xe0", &ReadOptions::default()).unwrap_err();
    assert_eq!(err, MidiError::NoTracks);
}

#[test]
fn same_key_overlaps_pair_first_in_first_out() {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(240)
        .note_on(0, 60, 91)
        .at(480)
        .note_off(0, 60)
        .at(960)
        .note_off(0, 60);
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (60, 240, 960)]);
    assert_eq!(s.notes[1].velocity, 91);
}

#[test]
fn at_one_tick_the_off_comes_before_the_on() {
    // The file writes the re-strike's note-on before the old note's off.
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(480)
        .note_on(0, 60, 100)
        .note_off(0, 60)
        .at(960)
        .note_off(0, 60);
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (60, 480, 960)]);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

#[test]
fn hanging_notes_unmatched_offs_and_zero_length_notes_are_warned_about() {
    let mut t = TrackBuilder::new();
    t.note_off(0, 50) // nothing sounding
        .note_on(0, 60, 90)
        .at(480)
        .note_off(0, 60)
        .note_on(0, 62, 90) // never released
        .at(600)
        .note_on(0, 64, 90)
        .note_off(0, 64) // zero length
        .at(2000)
        .end_of_track();
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (62, 480, 2000)]);
    let mut k = kinds(&s);
    k.sort_by_key(|k| format!("{k:?}"));
    assert_eq!(
        k,
        vec![
            WarningKind::HangingNote,
            WarningKind::UnmatchedNoteOff,
            WarningKind::ZeroLengthNote
        ]
    );
    let hanging = s
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::HangingNote)
        .unwrap();
    assert_eq!(hanging.track, Some(0));
    assert_eq!(hanging.tick, Some(480));
    assert!(
        hanging.to_string().contains("D4") && hanging.to_string().contains("0.500 s"),
        "{hanging}"
    );
    let unmatched = s
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::UnmatchedNoteOff)
        .unwrap();
    assert!(unmatched.message.contains("D3"), "{unmatched}");
    // The first event of the track: right after the chunk header.
    assert_eq!(unmatched.offset, Some(22));
}

#[test]
fn running_status_after_a_meta_event_is_salvaged() {
    let mut t = TrackBuilder::new();
    t.running_status(true).keep_running_status_across_meta(true);
    t.note_on(0, 60, 90)
        .at(480)
        .note_on(0, 60, 0)
        .track_name("lead")
        .note_on(0, 62, 90)
        .at(960)
        .note_on(0, 62, 0);
    let bytes = FileBuilder::new(0, 480).track(t).build();
    // midly alone stops at the second note, without an error.
    let midly = midly::Smf::parse(&bytes).unwrap();
    let midly_ons = midly.tracks[0]
        .iter()
        .filter(|e| {
            matches!(e.kind, midly::TrackEventKind::Midi { message: midly::MidiMessage::NoteOn { vel, .. }, .. } if vel > 0)
        })
        .count();
    assert_eq!(midly_ons, 1);

    let s = song(&bytes);
    assert_eq!(spans(&s), vec![(60, 0, 480), (62, 480, 960)]);
    assert_eq!(
        kinds(&s),
        vec![WarningKind::Salvaged, WarningKind::RunningStatusAfterMeta]
    );
    let w = &s.warnings[0];
    assert_eq!(w.track, Some(0));
    // MThd (14) + MTrk header (8) + on (4) + off (delta 2 + 2) + name (1 + 3 + 4): the
    // second note's delta time.
    let offset = 14 + 8 + 4 + 4 + 8;
    assert_eq!(w.offset, Some(offset), "{w}");
    assert!(w.to_string().contains(&format!("byte {offset:#x}")), "{w}");
    assert_eq!(s.warnings[1].offset, Some(offset));
}

#[test]
fn data_bytes_over_127_are_clamped() {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .channel_message(0xB0, &[7, 0xFF])
        .at(480)
        .note_off(0, 60)
        .note_on(0, 62, 0xC8)
        .at(960)
        .note_off(0, 62);
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (62, 480, 960)]);
    assert_eq!(s.notes[1].velocity, 127);
    assert_eq!(
        kinds(&s),
        vec![WarningKind::Salvaged, WarningKind::DataByteClamped]
    );
    assert_eq!(s.warnings[1].offset, Some(14 + 8 + 4 + 3));
    assert!(s.warnings[1].message.contains("2 data byte(s)"));
}

#[test]
fn a_track_length_10_bytes_short_is_read_to_the_next_track() {
    let mut short = TrackBuilder::new();
    scale(&mut short).declared_length(DeclaredLength::Off(-10));
    let mut second = TrackBuilder::new();
    second.note_on(1, 40, 90).at(480).note_off(1, 40);
    let s = song(&FileBuilder::new(1, 480).track(short).track(second).build());
    let mut expected = scale_spans();
    expected.insert(1, (40, 0, 480));
    assert_eq!(spans(&s), expected);
    assert_eq!(kinds(&s), vec![WarningKind::TrackLength]);
    assert_eq!(s.warnings[0].track, Some(0));
    assert_eq!(s.warnings[0].offset, Some(14));
}

#[test]
fn a_track_length_past_the_end_of_the_file_reads_what_is_there() {
    let mut t = TrackBuilder::new();
    scale(&mut t).declared_length(DeclaredLength::Off(50));
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), scale_spans());
    assert_eq!(kinds(&s), vec![WarningKind::TrackLength]);
    assert!(s.warnings[0].message.contains("cut short"));
}

#[test]
fn a_track_length_that_swallows_the_next_chunk_is_cut_at_end_of_track() {
    let mut long = TrackBuilder::new();
    long.note_on(0, 60, 90).at(480).note_off(0, 60);
    let mut second = TrackBuilder::new();
    second.note_on(1, 40, 90).at(480).note_off(1, 40);
    let second_len = second.chunk().len() as i64;
    long.declared_length(DeclaredLength::Off(second_len));
    let s = song(&FileBuilder::new(1, 480).track(long).track(second).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (40, 0, 480)]);
    assert_eq!(kinds(&s), vec![WarningKind::TrackLength]);
}

#[test]
fn a_truncated_file_keeps_the_notes_before_the_cut() {
    let mut t = TrackBuilder::new();
    scale(&mut t);
    let mut bytes = FileBuilder::new(0, 480).track(t).build();
    bytes.truncate(bytes.len() - 20);
    let s = song(&bytes);
    // 20 bytes: End of Track, 2 offs and 2 ons and a bit: the last notes are lost or hang.
    assert!(s.notes.len() >= 5 && s.notes.len() < 8, "{:?}", spans(&s));
    assert_eq!(spans(&s)[..5], scale_spans()[..5]);
    assert!(kinds(&s).contains(&WarningKind::TrackLength));
}

#[test]
fn trailing_bytes_track_counts_and_empty_tracks() {
    let mut t = TrackBuilder::new();
    scale(&mut t);
    let s = song(
        &FileBuilder::new(1, 480)
            .track_ref(&t)
            .track(TrackBuilder::new())
            .trailing(b"\r\n")
            .build(),
    );
    assert_eq!(spans(&s), scale_spans());
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);

    let s = song(
        &FileBuilder::new(0, 480)
            .track_ref(&t)
            .declared_tracks(3)
            .build(),
    );
    assert_eq!(spans(&s), scale_spans());
    assert_eq!(kinds(&s), vec![WarningKind::TrackCount]);
    assert!(s.warnings[0].message.contains("announces 3"));

    let s = song(
        &FileBuilder::new(0, 480)
            .track_ref(&t)
            .trailing(b"\x01\x02\x03\x04\x05\x06\x07\x08\x09")
            .build(),
    );
    assert_eq!(kinds(&s), vec![WarningKind::StrayBytes]);
}

#[test]
fn the_sustain_pedal_holds_released_notes_until_lifted_or_struck_again() {
    let mut t = TrackBuilder::new();
    t.controller(0, 64, 127)
        .note_on(0, 60, 90)
        .at(100)
        .note_off(0, 60)
        .note_on(0, 64, 90)
        .at(200)
        .note_off(0, 64)
        .at(300)
        .note_on(0, 64, 90) // re-strike ends the held E at 300
        .at(350)
        .note_off(0, 64)
        .at(500)
        .controller(0, 64, 0) // lifts: C and the second E end here
        .note_on(0, 67, 90)
        .at(600)
        .note_off(0, 67);
    let bytes = FileBuilder::new(0, 480).track(t).build();
    let s = song(&bytes);
    assert_eq!(
        spans(&s),
        vec![(60, 0, 500), (64, 100, 300), (64, 300, 500), (67, 500, 600)]
    );
    let dry = read(
        &bytes,
        &ReadOptions {
            sustain: false,
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        spans(&dry),
        vec![(60, 0, 100), (64, 100, 200), (64, 300, 350), (67, 500, 600)]
    );
}

#[test]
fn pitch_bend_is_a_curve_scaled_by_the_rpn_0_range() {
    let mut t = TrackBuilder::new();
    t.pitch_bend(0, 12288) // +1 semitone with the default ±2, before the note
        .note_on(0, 60, 90)
        .at(240)
        .pitch_bend(0, 16383)
        .at(480)
        .note_off(0, 60)
        .pitch_bend(0, 8192)
        .bend_range(0, 12, 0)
        .note_on(0, 62, 90)
        .at(600)
        .pitch_bend(0, 4096) // −6 semitones with ±12
        .at(960)
        .note_off(0, 62)
        .note_on(0, 64, 90)
        .at(1000)
        .note_off(0, 64);
    // Another channel's bend does not touch these notes.
    t.at(1000).pitch_bend(1, 0);
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    let bend = |i: usize| -> Vec<(u64, f64)> {
        s.notes[i]
            .bend
            .iter()
            .map(|b: &BendPoint| (b.tick, (b.semitones * 1000.0).round() / 1000.0))
            .collect()
    };
    assert_eq!(bend(0), vec![(0, 1.0), (240, 2.0)]);
    assert_eq!(bend(1), vec![(480, 0.0), (600, -6.0)]);
    // The bend stays where it was until it changes: E starts at −6.
    assert_eq!(bend(2), vec![(960, -6.0)]);
}

#[test]
fn hundreds_of_tempo_changes_do_not_drift() {
    let mut conductor = TrackBuilder::new();
    let mut exact_scaled: u128 = 0;
    for i in 0..500u64 {
        let us = 300_001 + (i as u32 % 7) * 33_333;
        conductor.at(i * 10).tempo(us);
        exact_scaled += 10 * u128::from(us);
    }
    let mut melody = TrackBuilder::new();
    melody.at(0).note_on(0, 60, 90).at(5000).note_off(0, 60);
    let s = song(
        &FileBuilder::new(1, 96)
            .track(conductor)
            .track(melody)
            .build(),
    );
    assert_eq!(
        u128::from(s.tempo.micros(5000)),
        (exact_scaled + 48) / 96,
        "the time of tick 5000 is the exact sum, rounded once"
    );
}

// ---------------------------------------------------------------- issue 17: real files

/// Item 1: a re-struck note with a single note-off (a strummed guitar) must not hang to the end
/// of the track and swallow the notes after it; FIFO stays where ons and offs balance.
#[test]
fn a_restruck_note_with_one_note_off_ends_at_the_next_off_of_its_key() {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(240)
        .note_on(0, 60, 91) // struck again, no off for the first
        .at(480)
        .note_off(0, 60)
        .at(960)
        .note_on(0, 60, 92)
        .at(1200)
        .note_off(0, 60)
        .note_on(0, 62, 90)
        .at(1440)
        .note_off(0, 62)
        .at(4000)
        .end_of_track();
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    // FIFO alone gave 0–480, 240–1200 and 960–4000 (hanging to the end).
    assert_eq!(
        spans(&s),
        vec![
            (60, 0, 480),
            (60, 240, 480),
            (60, 960, 1200),
            (62, 1200, 1440)
        ]
    );
    assert_eq!(kinds(&s), vec![WarningKind::RestruckNote]);
    let w = &s.warnings[0];
    assert_eq!((w.track, w.tick, w.channel), (Some(0), Some(240), Some(0)));
    // MThd 14 + MTrk 8 + the first on (4): the second on's delta time.
    assert_eq!(w.offset, Some(14 + 8 + 4));
    assert!(
        w.to_string().contains("C4") && w.to_string().contains("0.250 s"),
        "{w}"
    );

    // Balanced ons and offs: first in, first out as before, without a warning.
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(240)
        .note_on(0, 60, 91)
        .at(480)
        .note_off(0, 60)
        .at(960)
        .note_off(0, 60);
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480), (60, 240, 960)]);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

/// Item 2: a conductor track whose length runs past the end of the file must not swallow
/// the tracks after it.
#[test]
fn a_track_length_past_the_end_of_the_file_does_not_swallow_the_next_tracks() {
    let mut conductor = TrackBuilder::new();
    conductor
        .track_name("Conductor")
        .tempo(600_000)
        .declared_length(DeclaredLength::Off(1000));
    let mut melody = TrackBuilder::new();
    melody.track_name("Melody");
    scale(&mut melody);
    let mut bass = TrackBuilder::new();
    bass.note_on(1, 40, 90).at(480).note_off(1, 40);
    let s = song(
        &FileBuilder::new(1, 480)
            .track(conductor)
            .track(melody)
            .track(bass)
            .build(),
    );
    let mut expected = scale_spans();
    expected.insert(1, (40, 0, 480));
    assert_eq!(spans(&s), expected);
    assert_eq!(s.tracks.len(), 3);
    assert_eq!(s.track_name(1), Some("Melody"));
    assert_eq!(s.tempo.micros(480), 600_000);
    assert_eq!(kinds(&s), vec![WarningKind::TrackLength]);
    let w = &s.warnings[0];
    assert_eq!((w.track, w.offset), (Some(0), Some(14)));
    assert!(w.message.contains("past the end of the file"), "{w}");
    assert!(w.message.contains("next chunk"), "{w}");
}

/// Item 3 (the reader's half): a cut file says where it is cut.
#[test]
fn a_file_cut_short_says_at_which_byte() {
    let mut t = TrackBuilder::new();
    scale(&mut t);
    let mut bytes = FileBuilder::new(0, 480).track(t).build();
    bytes.truncate(30);
    let s = song(&bytes);
    let w = s
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::TrackLength)
        .expect("a track length warning");
    assert!(w.message.contains("cut short at byte 0x1e (30)"), "{w}");
}

/// Item 4: a meta or sysex event whose length runs past the end of the track must not take
/// the rest of the track with it silently.
#[test]
fn a_meta_or_sysex_length_past_the_end_of_the_track_loses_only_that_event() {
    for (what, event) in [
        // A text event "hello" declaring 200 bytes.
        ("meta", b"\x00\xFF\x01\x81\x48hello".to_vec()),
        // A sysex declaring 300 bytes, with 4 bytes and its F7.
        ("sysex", b"\x00\xF0\x82\x2C\x7E\x7F\x09\x01\xF7".to_vec()),
    ] {
        let mut t = TrackBuilder::new();
        for (i, key) in [60u8, 62, 64, 65, 67].iter().enumerate() {
            let at = i as u64 * 480;
            t.at(at).note_on(0, *key, 90).at(at + 480).note_off(0, *key);
            if i == 1 {
                t.raw(&event);
            }
        }
        let bytes = FileBuilder::new(0, 480).track(t).build();
        let s = song(&bytes);
        // Before: 2 of the 5 notes, and no word of the rest.
        assert_eq!(spans(&s), scale_spans()[..5].to_vec(), "{what}");
        let w = s
            .warnings
            .iter()
            .find(|w| w.kind == WarningKind::EventLength)
            .unwrap_or_else(|| panic!("{what}: no EventLength warning in {:?}", s.warnings));
        assert_eq!(w.track, Some(0), "{what}");
        let at = bytes
            .windows(event.len())
            .position(|win| win == event.as_slice())
            .unwrap();
        assert_eq!(w.offset, Some(at), "{what}: {w}");
        assert!(w.message.contains("read on"), "{what}: {w}");
    }

    // Nothing after it reads as events (the file is cut inside it): the rest is lost, said.
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90).at(480).note_off(0, 60);
    t.raw(b"\x00\xFF\x01\x81\x48hello").without_end_of_track();
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(60, 0, 480)]);
    let w = s
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::EventLength)
        .expect("an EventLength warning");
    assert!(w.message.contains("the rest of the track is lost"), "{w}");
}

/// Item 10: a tempo of 0 is ignored with a warning, not played as 1 µs a quarter note.
#[test]
fn a_tempo_of_0_is_ignored_with_a_warning() {
    let mut conductor = TrackBuilder::new();
    conductor.tempo(0).at(960).tempo(0);
    let mut t = TrackBuilder::new();
    scale(&mut t);
    let s = song(&FileBuilder::new(1, 480).track(conductor).track(t).build());
    assert_eq!(spans(&s), scale_spans());
    assert_eq!(s.tempo.micros(480), 500_000);
    assert_eq!(s.tempo.micros(1920), 2_000_000);
    assert_eq!(
        kinds(&s),
        vec![WarningKind::BadTempo, WarningKind::BadTempo]
    );
    assert_eq!(s.warnings[0].offset, Some(14 + 8));
    assert_eq!(s.warnings[1].tick, Some(960));
    assert!(s.warnings[0].message.contains("tempo of 0"));
}

/// Item 10: SMPTE with 0 ticks per frame names frames, not quarter notes.
#[test]
fn smpte_with_0_ticks_per_frame_says_so() {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90).at(10).note_off(0, 60);
    let err = read(
        &FileBuilder::smpte(0, 25, 0).track(t).build(),
        &ReadOptions::default(),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("25 frames per second with 0 ticks per frame"),
        "{text}"
    );
    assert!(!text.contains("quarter note"), "{text}");
}

/// Item 10: zero-length drum hits are counted apart and carry their channel, so that an import
/// that leaves the drums out can leave their warnings out too.
#[test]
fn zero_length_notes_carry_their_channel_and_drums_are_counted_apart() {
    let mut t = TrackBuilder::new();
    for i in 0..12u64 {
        t.at(i * 120).note_on(9, 36, 100).note_off(9, 36);
        match i {
            0 => {
                t.note_on(0, 60, 90).note_off(0, 60);
            }
            4 => {
                t.note_on(0, 62, 90);
            }
            8 => {
                t.note_off(0, 62);
            }
            _ => {}
        }
    }
    let s = song(&FileBuilder::new(0, 480).track(t).build());
    assert_eq!(spans(&s), vec![(62, 480, 960)]);
    let zero: Vec<_> = s
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::ZeroLengthNote)
        .collect();
    // The melody's one, 8 drum hits listed and "and 4 more … (drums)".
    assert_eq!(zero.len(), 10, "{zero:?}");
    assert_eq!(zero.iter().filter(|w| w.channel == Some(9)).count(), 9);
    assert!(
        zero.iter()
            .any(|w| w.channel == Some(9) && w.message.contains("4 more"))
    );
    assert_eq!(zero.iter().filter(|w| w.channel == Some(0)).count(), 1);
}
