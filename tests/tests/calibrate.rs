//! `servoscore calibrate` (the scale search) and `servoscore pitch`, run as a user would.

use std::path::{Path, PathBuf};

use serde_json::Value;
use servoscore_plugin_sdk::Calibration;
use servoscore_tests::{assert_exit, run_in, text, workspace_root};

fn mary() -> String {
    workspace_root()
        .join("scores/mary.score")
        .display()
        .to_string()
}

/// Each note's `cents_error` in a play report.
fn cents_errors(out: &Path) -> Vec<f64> {
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    report["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["cents_error"].as_f64().expect("every note was heard"))
        .collect()
}

/// The "done when": calibrate the simulated rig, then Mary plays every note within ±10
/// cents, where the nominal calibration played it out of tune.
#[test]
fn calibrate_then_play_puts_every_note_of_mary_in_tune() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(dir.path(), &["calibrate"]);
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    assert!(
        out.contains("wrote sim-calibration.toml: 36 point(s), 1 not found, check within ±3 cents"),
        "{out}"
    );
    assert!(
        out.contains("not found: D6 (1174.66 Hz): above the highest pitch"),
        "{out}"
    );
    let progress = text(&o.stderr);
    assert!(
        progress.contains("searching 37 pitch(es) on rig 'sim'"),
        "{progress}"
    );
    assert!(progress.contains("  C4 "), "{progress}");
    let file = dir.path().join("sim-calibration.toml");
    let calibration = Calibration::from_toml_str(&std::fs::read_to_string(&file).unwrap())
        .expect("the written calibration reads back");
    assert!(!calibration.nominal);
    assert_eq!(calibration.map.points().len(), 36);
    assert_eq!(calibration.measurement.as_ref().unwrap().rig, "sim");

    let calibrated = dir.path().join("calibrated");
    let o = run_in(
        dir.path(),
        &[
            "play",
            &mary(),
            "--calibration",
            file.to_str().unwrap(),
            "--out",
            calibrated.to_str().unwrap(),
        ],
    );
    assert_exit(&o, 0);
    let tuned = cents_errors(&calibrated);
    assert_eq!(tuned.len(), 26);
    assert!(
        tuned.iter().all(|c| c.abs() <= 10.0),
        "calibrated: {tuned:?}"
    );

    let nominal = dir.path().join("nominal");
    let o = run_in(
        dir.path(),
        &["play", &mary(), "--out", nominal.to_str().unwrap()],
    );
    assert_exit(&o, 0);
    let untuned = cents_errors(&nominal);
    assert!(
        untuned.iter().all(|c| c.abs() > 20.0),
        "nominal: {untuned:?}"
    );
}

/// A calibration that fails (here: the instrument lies lower than the rig says, so nothing
/// sounds) names the notes and leaves the file it would have replaced as it was.
#[test]
fn a_failed_calibration_leaves_the_previous_file_intact() {
    let dir = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap();
    let lowered = rig.replace(
        "[hardware.config.otamatone]\ntop = [0.25, 0.10, 0.15]\ntoward = [0.25, 0.30, 0.15]",
        "[hardware.config.otamatone]\ntop = [0.25, 0.10, 0.13]\ntoward = [0.25, 0.30, 0.13]",
    );
    assert_ne!(lowered, rig);
    let rig_path = dir.path().join("lowered.toml");
    std::fs::write(&rig_path, lowered).unwrap();
    let previous = "# my previous calibration\n";
    let cal = dir.path().join("mine.toml");
    std::fs::write(&cal, previous).unwrap();
    let o = run_in(
        dir.path(),
        &[
            "calibrate",
            "--rig",
            rig_path.to_str().unwrap(),
            "--notes",
            "c4,e4",
            "-o",
            cal.to_str().unwrap(),
        ],
    );
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(err.contains("C4 (261.63 Hz): no sound"), "{err}");
    assert!(err.contains("was left as it was"), "{err}");
    assert_eq!(std::fs::read_to_string(&cal).unwrap(), previous);
}

/// A real room's microphone picks up mains hum. The scale search hears the room before its
/// first press and listens through the front end: with hum 16 dB under full scale (without the
/// front end, at this level, no press was heard as sounding and nothing was found) it finds
/// what it finds in a clean room.
#[test]
fn the_scale_search_hears_through_mains_hum_as_in_a_clean_room() {
    let dir = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap();
    let humming = rig.replacen(
        "\n[robot]\n",
        "\n[hardware.config.otamatone.mains]\nhz = 50.03\nharmonics_dbfs = [-16, -22, -18, -24, -26, -30]\n\n[robot]\n",
        1,
    );
    assert_ne!(humming, rig);
    let rig_path = dir.path().join("humming.toml");
    std::fs::write(&rig_path, humming).unwrap();
    let calibrate = |name: &str, rig: Option<&Path>| -> Calibration {
        let cal = dir.path().join(name);
        let mut args = vec![
            "calibrate",
            "--notes",
            "c4,e4,g4,c5",
            "-o",
            cal.to_str().unwrap(),
        ];
        if let Some(rig) = rig {
            args.extend(["--rig", rig.to_str().unwrap()]);
        }
        let o = run_in(dir.path(), &args);
        assert_exit(&o, 0);
        let out = text(&o.stdout);
        assert!(out.contains("4 point(s), 0 not found"), "{out}");
        Calibration::from_toml_str(&std::fs::read_to_string(&cal).unwrap()).unwrap()
    };
    let clean = calibrate("clean.toml", None);
    let humming = calibrate("humming.toml", Some(&rig_path));
    for (c, h) in clean.map.points().iter().zip(humming.map.points()) {
        assert!(
            (c.position_mm - h.position_mm).abs() < 0.05,
            "{} Hz: {} mm in the clean room, {} mm with hum",
            c.hz,
            c.position_mm,
            h.position_mm
        );
    }
    for record in humming.records.iter().flatten() {
        assert!(record.spread_cents.unwrap() < 0.5, "{record:?}");
        assert!(record.residual_cents.unwrap().abs() < 1.5, "{record:?}");
    }
    let room = humming.measurement.unwrap().room.unwrap();
    assert!(room.contains("mains hum at 50.03 Hz subtracted"), "{room}");
    let clean_room = clean.measurement.unwrap().room.unwrap();
    assert!(clean_room.contains("no mains hum"), "{clean_room}");
}

#[test]
fn calibrate_names_a_bad_note_or_range() {
    let dir = tempfile::tempdir().unwrap();
    for (args, expected) in [
        (&["--notes", "c4,h4"][..], "--notes: 'h4' is not a note"),
        (&["--range", "c4"][..], "--range: 'c4' is not a range"),
        (&["--range", "c4..x9"][..], "--range: 'x9' is not a note"),
    ] {
        let mut all = vec!["calibrate"];
        all.extend_from_slice(args);
        let o = run_in(dir.path(), &all);
        assert_exit(&o, 1);
        assert!(text(&o.stderr).contains(expected), "{}", text(&o.stderr));
    }
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "nothing written"
    );
}

// ---------------------------------------------------------------- pitch

/// A WAV file's bytes: `channels` interleaved, `bits` per sample (16 or 24 integer, 32 float).
fn wav_bytes(samples: &[f64], rate: u32, channels: u16, bits: u16) -> Vec<u8> {
    let float = bits == 32;
    let bytes_per = usize::from(bits / 8);
    let mut data = Vec::new();
    for &x in samples {
        for _ in 0..channels {
            match bits {
                16 => data.extend_from_slice(&((x * 32767.0).round() as i16).to_le_bytes()),
                24 => {
                    data.extend_from_slice(&((x * 8_388_607.0).round() as i32).to_le_bytes()[..3])
                }
                _ => data.extend_from_slice(&(x as f32).to_le_bytes()),
            }
        }
    }
    let block = channels * bits / 8;
    let mut out = Vec::new();
    out.extend_from_slice(b"RIFF");
    out.extend_from_slice(&(36 + data.len() as u32).to_le_bytes());
    out.extend_from_slice(b"WAVEfmt ");
    out.extend_from_slice(&16u32.to_le_bytes());
    out.extend_from_slice(&(if float { 3u16 } else { 1u16 }).to_le_bytes());
    out.extend_from_slice(&channels.to_le_bytes());
    out.extend_from_slice(&rate.to_le_bytes());
    out.extend_from_slice(&(rate * u32::from(block)).to_le_bytes());
    out.extend_from_slice(&block.to_le_bytes());
    out.extend_from_slice(&bits.to_le_bytes());
    out.extend_from_slice(b"data");
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(&data);
    assert_eq!(
        data.len(),
        samples.len() * usize::from(channels) * bytes_per
    );
    out
}

/// Half a second of silence, then one second of a harmonic tone at `hz`, then silence.
fn tone(hz: f64, rate: u32) -> Vec<f64> {
    let r = f64::from(rate);
    (0..(2.0 * r) as usize)
        .map(|i| {
            let t = i as f64 / r;
            if !(0.5..1.5).contains(&t) {
                return 0.0;
            }
            let w = std::f64::consts::TAU * hz * t;
            0.4 * w.sin() + 0.2 * (2.0 * w).sin() + 0.1 * (3.0 * w).sin()
        })
        .collect()
}

/// The CSV rows (time, hz, note, cents, confidence) of `servoscore pitch --csv`.
fn rows(csv: &str) -> Vec<(f64, f64, String, String)> {
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("time_s,hz,note,cents,confidence"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 5, "{l}");
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].to_string(),
                f[3].to_string(),
            )
        })
        .collect()
}

#[test]
fn pitch_reads_16_24_bit_and_float_wav_mono_or_stereo_at_any_rate() {
    let dir = tempfile::tempdir().unwrap();
    for (name, hz, rate, channels, bits, note) in [
        ("a4-16-mono-44k.wav", 440.0, 44_100, 1, 16, "A4"),
        ("c4-24-stereo-48k.wav", 261.63, 48_000, 2, 24, "C4"),
        ("e5-float-stereo-22k.wav", 659.26, 22_050, 2, 32, "E5"),
    ] {
        let wav = dir.path().join(name);
        std::fs::write(&wav, wav_bytes(&tone(hz, rate), rate, channels, bits)).unwrap();
        let csv = dir.path().join(format!("{name}.csv"));
        let svg = dir.path().join(format!("{name}.svg"));
        let o = run_in(
            dir.path(),
            &[
                "pitch",
                wav.to_str().unwrap(),
                "--csv",
                csv.to_str().unwrap(),
                "--plot",
                svg.to_str().unwrap(),
            ],
        );
        assert_exit(&o, 0);
        let rows = rows(&std::fs::read_to_string(&csv).unwrap());
        // One row per 10 ms over the 2 s.
        assert!(
            (190..=201).contains(&rows.len()),
            "{name}: {} rows",
            rows.len()
        );
        for (t, f, n, c) in &rows {
            if (0.6..1.4).contains(t) {
                let cents = 1200.0 * (f / hz).log2();
                assert!(
                    cents.abs() < 2.0,
                    "{name} at {t} s: {f} Hz ({cents:+.2} cents)"
                );
                assert_eq!(n, note, "{name} at {t} s");
            } else if !(0.4..1.6).contains(t) {
                assert_eq!(*f, 0.0, "{name} at {t} s: silence must be unvoiced");
                assert!(n.is_empty() && c.is_empty(), "{name} at {t} s");
            }
        }
        let printed = text(&o.stdout);
        assert!(
            printed.starts_with("time_s\thz\tnote\tcents\tconfidence\n"),
            "{printed}"
        );
        assert!(
            text(&o.stderr).contains(&format!("({note}")),
            "{}",
            text(&o.stderr)
        );
        assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    }
}

#[test]
fn pitch_gives_clear_errors_for_missing_and_broken_wav_files() {
    let dir = tempfile::tempdir().unwrap();
    let not_wav = dir.path().join("notes.wav");
    std::fs::write(&not_wav, "this is text, not audio\n").unwrap();
    let truncated = dir.path().join("truncated.wav");
    let full = wav_bytes(&tone(440.0, 8000), 8000, 1, 16);
    std::fs::write(&truncated, &full[..30]).unwrap();
    let empty = dir.path().join("empty.wav");
    std::fs::write(&empty, wav_bytes(&[], 8000, 1, 16)).unwrap();
    let missing: PathBuf = dir.path().join("missing.wav");
    // A-law (format tag 6): a real WAV, but compressed.
    let alaw = dir.path().join("alaw.wav");
    let mut bytes = wav_bytes(&tone(440.0, 8000), 8000, 1, 16);
    bytes[20..22].copy_from_slice(&6u16.to_le_bytes());
    std::fs::write(&alaw, bytes).unwrap();
    for (path, expected) in [
        (&not_wav, "cannot read"),
        (&truncated, "cannot read"),
        (&empty, "holds no audio samples"),
        (&missing, "cannot open audio file"),
        (&alaw, "not supported"),
    ] {
        let o = run_in(dir.path(), &["pitch", path.to_str().unwrap()]);
        assert_exit(&o, 1);
        let err = text(&o.stderr);
        assert!(
            err.contains(expected) && err.contains(path.file_name().unwrap().to_str().unwrap()),
            "{}: {err}",
            path.display()
        );
        // One error, said once, with what to do.
        assert_eq!(err.matches("error:").count(), 1, "{err}");
        assert!(!err.contains("panicked"), "{err}");
        if path != &empty {
            assert!(err.contains("; check") || err.contains("; use"), "{err}");
        }
    }
    // The reason is not repeated (it used to be printed again as the error's source).
    let o = run_in(dir.path(), &["pitch", alaw.to_str().unwrap()]);
    assert_eq!(
        text(&o.stderr).matches("not supported").count(),
        1,
        "{}",
        text(&o.stderr)
    );
}

/// `servoscore pitch WAV --csv … EXTRA` in `dir`, which must succeed: its CSV rows and what it
/// printed on stderr.
fn pitch_csv(dir: &Path, wav: &Path, extra: &[&str]) -> (Vec<(f64, f64, String, String)>, String) {
    let csv = dir.join("pitch.csv");
    let mut args = vec![
        "pitch",
        wav.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run_in(dir, &args);
    assert_exit(&o, 0);
    (
        rows(&std::fs::read_to_string(&csv).unwrap()),
        text(&o.stderr),
    )
}

/// A recording made in a room: `seconds` of each part, the notes at `amplitude`, with a DC
/// offset and mains hum whose 3rd harmonic (150.4 Hz) sits beside D3 (146.8 Hz).
fn room_recording(parts: &[(Option<f64>, f64)], amplitude: f64, rate: u32) -> Vec<f64> {
    let r = f64::from(rate);
    let mut out = Vec::new();
    for &(hz, seconds) in parts {
        for i in 0..(seconds * r) as usize {
            let t = i as f64 / r;
            out.push(hz.map_or(0.0, |hz| {
                (1..=6)
                    .map(|k| {
                        amplitude / k as f64 * (std::f64::consts::TAU * hz * k as f64 * t).sin()
                    })
                    .sum()
            }));
        }
    }
    for (i, x) in out.iter_mut().enumerate() {
        let t = i as f64 / r;
        let w = std::f64::consts::TAU * 50.13 * t;
        *x += 0.02 + 0.0005 * w.sin() + 0.0025 * (3.0 * w + 1.0).sin();
    }
    out
}

#[test]
fn pitch_takes_a_room_s_hum_dc_and_level_out_and_names_clipping() {
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("room.wav");
    let parts = [
        (None, 1.0),
        (Some(146.83), 1.0),
        (None, 0.6),
        (Some(220.0), 1.0),
        (None, 1.0),
    ];
    std::fs::write(
        &wav,
        wav_bytes(&room_recording(&parts, 0.01, 44_100), 44_100, 1, 16),
    )
    .unwrap();
    let silent = |t: f64| t < 0.95 || (2.1..2.55).contains(&t) || t > 3.7;
    let track = |extra: &[&str]| pitch_csv(dir.path(), &wav, extra);
    // As recorded, the hum is heard as a note in the silences.
    let (raw, _) = track(&["--raw"]);
    let hum_heard = raw
        .iter()
        .filter(|(t, f, ..)| silent(*t) && *f > 0.0)
        .count();
    assert!(
        hum_heard > 100,
        "{hum_heard} voiced rows in the raw silences"
    );
    // Through the front end: the silences are silent and both notes are heard in tune.
    let (rows, stderr) = track(&[]);
    assert!(stderr.contains("mains hum at 50.1"), "{stderr}");
    assert!(stderr.contains("DC +0.0200 removed"), "{stderr}");
    for (t, f, n, _) in &rows {
        if silent(*t) {
            assert_eq!(*f, 0.0, "at {t} s the room was heard as {f} Hz\n{stderr}");
        }
        for (from, to, hz, name) in [(1.1, 1.9, 146.83, "D3"), (2.7, 3.5, 220.0, "A3")] {
            if (from..to).contains(t) {
                assert!((1200.0 * (f / hz).log2()).abs() < 3.0, "at {t} s: {f} Hz");
                assert_eq!(n, name);
            }
        }
    }
    // A recording that clips is named with the time.
    let loud = dir.path().join("loud.wav");
    let mut clipped = tone(440.0, 44_100);
    for x in &mut clipped[(0.8 * 44_100.0) as usize..(0.9 * 44_100.0) as usize] {
        *x = (*x * 4.0).clamp(-1.0, 1.0);
    }
    std::fs::write(&loud, wav_bytes(&clipped, 44_100, 1, 16)).unwrap();
    let o = run_in(dir.path(), &["pitch", loud.to_str().unwrap()]);
    assert_exit(&o, 0);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("warning:") && stderr.contains("clipped") && stderr.contains("at 0.80 s"),
        "{stderr}"
    );
}

#[test]
fn pitch_listens_over_the_range_it_is_given() {
    // A bassoon's D2 (73.4 Hz) is below the otamatone's range: unheard by default, heard with
    // --min-hz.
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("d2.wav");
    std::fs::write(&wav, wav_bytes(&tone(73.42, 44_100), 44_100, 1, 16)).unwrap();
    let heard = |extra: &[&str]| {
        pitch_csv(dir.path(), &wav, extra)
            .0
            .into_iter()
            .filter(|(t, ..)| (0.7..1.3).contains(t))
            .map(|(_, f, n, _)| (f, n))
            .collect::<Vec<_>>()
    };
    assert!(heard(&[]).iter().all(|(_, n)| n != "D2"));
    for low in [
        heard(&["--instrument", "bassoon"]),
        heard(&["--instrument", "Voice", "--min-hz", "60"]),
        heard(&["--min-hz", "55", "--max-hz", "700"]),
    ] {
        assert!(
            low.iter()
                .all(|(f, n)| n == "D2" && (1200.0 * (f / 73.42).log2()).abs() < 2.0),
            "{low:?}"
        );
    }
    let o = run_in(
        dir.path(),
        &["pitch", wav.to_str().unwrap(), "--instrument", "kazoo"],
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr)
            .contains("no such instrument family; the families are otamatone, voice, violin"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(
        dir.path(),
        &[
            "pitch",
            wav.to_str().unwrap(),
            "--min-hz",
            "800",
            "--max-hz",
            "400",
        ],
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("--min-hz 800 and --max-hz 400"),
        "{}",
        text(&o.stderr)
    );
}

/// Half a second of silence, then each of `notes` (Hz, seconds) as a tone of the harmonic
/// `amplitudes` (the fundamental first), then half a second of silence.
fn melody_recording(notes: &[(f64, f64)], amplitudes: &[f64], rate: u32) -> Vec<f64> {
    let r = f64::from(rate);
    let silence = vec![0.0; (0.5 * r) as usize];
    let mut out = silence.clone();
    for &(hz, seconds) in notes {
        out.extend((0..(seconds * r) as usize).map(|i| {
            let w = std::f64::consts::TAU * hz * i as f64 / r;
            amplitudes
                .iter()
                .enumerate()
                .map(|(k, a)| 0.2 * a * ((k + 1) as f64 * w).sin())
                .sum::<f64>()
        }));
    }
    out.extend(silence);
    out
}

#[test]
fn pitch_with_a_score_hears_each_note_near_its_pitch_and_a_wrong_note_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let score = dir.path().join("ced.score");
    std::fs::write(&score, "+++\ntempo = \"4=120\"\n+++\no4 c4 d e\n").unwrap();
    // Played with D#4 for the D: reported a semitone sharp, not put right by the score.
    let wav = dir.path().join("wrong.wav");
    let played = [(261.63, 0.5), (311.13, 0.5), (329.63, 0.5)];
    let samples = melody_recording(&played, &[1.0, 0.5, 0.25], 44_100);
    std::fs::write(&wav, wav_bytes(&samples, 44_100, 1, 16)).unwrap();
    let args = ["--score", score.to_str().unwrap(), "--score-at", "0.5"];
    let (track, err) = pitch_csv(dir.path(), &wav, &args);
    assert!(
        err.contains("3 notes, 2 heard within 50 cents of the score, 1 not")
            && err.contains("note 2 D4 at 0.50 s: heard D#4 (+100 cents)"),
        "{err}"
    );
    let held: Vec<&str> = track
        .iter()
        .filter(|(t, ..)| (1.1..1.4).contains(t))
        .map(|(_, _, n, _)| n.as_str())
        .collect();
    assert!(
        !held.is_empty() && held.iter().all(|&n| n == "D#4"),
        "{held:?}"
    );
    // An E4 whose second harmonic is far stronger than its fundamental: the free tracker takes
    // it an octave up, the search near the score's E4 finds its clearer period.
    let score = dir.path().join("e.score");
    std::fs::write(&score, "+++\ntempo = \"4=60\"\n+++\no4 e4\n").unwrap();
    let wav = dir.path().join("e4.wav");
    let samples = melody_recording(&[(329.63, 1.0)], &[0.05, 1.0, 0.15, 0.4, 0.1], 44_100);
    std::fs::write(&wav, wav_bytes(&samples, 44_100, 1, 16)).unwrap();
    let held = |extra: &[&str]| -> Vec<String> {
        pitch_csv(dir.path(), &wav, extra)
            .0
            .into_iter()
            .filter(|(t, ..)| (0.6..1.4).contains(t))
            .map(|(.., n, _)| n)
            .collect()
    };
    let free = held(&[]);
    assert!(free.iter().all(|n| n == "E5"), "{free:?}");
    let args = ["--score", score.to_str().unwrap(), "--score-at", "0.5"];
    let informed = held(&args);
    assert!(
        informed.len() == free.len() && informed.iter().all(|n| n == "E4"),
        "{informed:?}"
    );
    // A score that does not compile is refused, naming it; --score-at needs --score.
    std::fs::write(&score, "o4 c4 q9\n").unwrap();
    let o = run_in(
        dir.path(),
        &[
            "pitch",
            wav.to_str().unwrap(),
            "--score",
            score.to_str().unwrap(),
        ],
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("the score has errors (above); fix them"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(
        dir.path(),
        &["pitch", wav.to_str().unwrap(), "--score-at", "1"],
    );
    assert_ne!(o.status.code(), Some(0));
}

#[test]
fn pitch_writes_where_notes_begin() {
    // Three notes without gaps, the third an octave up, then silence: three onsets, none where
    // the sound stops.
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("three.wav");
    let played = [(261.63, 0.5), (311.13, 0.5), (523.25, 0.5)];
    let samples = melody_recording(&played, &[1.0, 0.5, 0.25], 44_100);
    std::fs::write(&wav, wav_bytes(&samples, 44_100, 1, 16)).unwrap();
    let csv = dir.path().join("onsets.csv");
    let o = run_in(
        dir.path(),
        &[
            "pitch",
            wav.to_str().unwrap(),
            "--onsets",
            csv.to_str().unwrap(),
        ],
    );
    assert_exit(&o, 0);
    assert!(text(&o.stderr).contains("3 onsets"), "{}", text(&o.stderr));
    let text_csv = std::fs::read_to_string(&csv).unwrap();
    let onsets: Vec<f64> = text_csv
        .lines()
        .skip(1)
        .map(|l| l.parse().unwrap())
        .collect();
    assert_eq!(text_csv.lines().next(), Some("onset_s"));
    assert_eq!(onsets.len(), 3, "{onsets:?}");
    for (found, truth) in onsets.iter().zip([0.5, 1.0, 1.5]) {
        assert!((found - truth).abs() < 0.010, "{onsets:?}");
    }
}
