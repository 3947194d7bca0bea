#!/usr/bin/env python3
"""Pitch tracking on real sampled instruments: servoscore's tracker against aubio (yinfft) and
pYIN (librosa), on General MIDI instruments of a SoundFont (docs/pitch-detection.md, "Real
sampled instruments (SoundFont)").

Usage:
  python3 -m venv /tmp/pitchvenv
  /tmp/pitchvenv/bin/pip install numpy scipy aubio librosa mido soundfile
  apt-get install fluidsynth fluid-soundfont-gm         # Debian: fluidsynth 2.3, FluidR3_GM.sf2
  OMP_NUM_THREADS=1 /tmp/pitchvenv/bin/python tests/oracle/pitch_soundfont.py \
      [--servoscore target/release/servoscore] [--quick] [--keep DIR] [--conditions "dry,0 dB"]
      [--trackers "servoscore free,aubio yinfft"]

Nothing is committed but this script: it writes its material at run time, in a temporary
directory (--keep DIR keeps it there):

- MIDI files (written with mido, 960 ticks a second) for each instrument of INSTRUMENTS (GM
  program, a base note inside its range) and each piece of PIECES, transposed to the base note:
  `scale` (a major scale up and down, 0.5 s notes sounding 0.45 s), `sixteenths` (broken chords
  in 150 ms sixteenths, legato), `tune` (Ode to Joy, 0.6 s beats, notes sounding 90 % of their
  length), `repeated` (eight 0.25 s notes on one pitch sounding 0.2 s, then eight on the fifth).
  Each piece starts after 0.5 s of silence, velocity 90, and ends 1.5 s after its last note-off
  (room for the release).
- each rendered by `fluidsynth -ni -R 0 -C 0 -F out.wav -r 44100 FluidR3_GM.sf2 file.mid`
  (its own reverb and chorus off: the dry sound is the sample), mixed to mono and scaled so that
  its RMS between note-ons and note-offs is 0.1 (-20 dBFS; fluidsynth's default gain leaves it
  near -40 dBFS).
- conditions, each written as 32-bit float WAV: `dry` (the render as it is); `20 dB`, `10 dB`,
  `0 dB`: white Gaussian noise over the whole file, silences included, of power
  P_signal / 10^(SNR/10) with P_signal the mean square of the render over the frames the truth
  calls voiced, seeded by the instrument, piece and SNR (CRC-32); `reverb`: the render plus its
  convolution with a synthetic impulse response, white Gaussian noise (seed 21) under an
  exponential envelope falling 60 dB in 1.5 s (RT60 1.5 s), 2 s long, starting 10 ms after the
  direct sound, scaled so that the reverberant part has the same energy as the direct part
  (direct-to-reverberant ratio 0 dB over the whole piece).

The truth, one frame every 10 ms from the file's first sample, comes from the MIDI notes read
back from the file: a frame is voiced from 20 ms after a note-on to its note-off, with the
note's equal-tempered pitch (A4 = 440 Hz) moved by the instrument's tuning offset; the first
20 ms of a note and everything after a note-off (the release tail) are unvoiced. RPA figures
count truth-voiced frames only, so the release tail is never scored.

Tuning offset: the SoundFont's samples are not tuned exactly to the MIDI pitch. For each tracker
and instrument the offset is the median, over the held frames of the dry render, of the
tracker's cents from the MIDI pitch (frames within ±100 cents only); held frames are those from
100 ms after the note-on to 100 ms before the note-off of notes at least 300 ms long. It is
applied to that tracker's truth in every condition, and the offsets are printed.

Metrics, each tracker on each condition, per instrument and pooled over all instruments (frames
summed, not averages of averages):
- RPA50: truth-voiced frames whose estimate is within 50 cents of the truth (mir_eval's raw pitch
  accuracy: the tracker's best guess counts even where it calls the frame unvoiced; servoscore's
  CSV gives no guess on an unvoiced frame, hz 0, which counts as wrong);
- RPA50v: the same, counting only the frames the tracker also calls voiced;
- onset RPA: RPA50 on the frames 30–60 ms after a note-on (their truth voiced); and, as a
  diagnostic, RPA50 on the frames at least 100 ms after a note-on (the note settled);
- held median: median absolute cents from the truth over the held frames (a frame without a
  guess counts as infinitely far); and, as a diagnostic, the same with one offset per instrument
  and MIDI key instead of one per instrument (the SoundFont tunes each sample on its own, so
  this figure is the tracker's spread about each note's own median);
- CPU s per s: the tracker's CPU time (user + system) divided by the audio's length; for
  servoscore the whole process (reading the WAV included), for aubio and pYIN the analysis call
  only (the samples already in memory), after one warm-up call for pYIN's compiled code.

Trackers (TRACKERS; add one by writing a function like track_aubio and a row):
- `servoscore free`: `SERVOSCORE pitch WAV --csv OUT` with `--instrument FAMILY`, or
  `--min-hz/--max-hz` for the synth leads, through the microphone front end (the default of
  `pitch` on a recording: DC, hum, level, and a silence gate 12 dB above the quietest stretch,
  docs/microphone.md); estimates at their own CSV times, each truth frame takes the estimate
  nearest in time (within 5 ms);
- `servoscore free --raw`: the same with `--raw` (no front end: the tracker alone);
- `servoscore score-informed`: `SERVOSCORE pitch --score SCORE.mid WAV --csv OUT` (the piece's
  own MIDI file; its time 0 is the WAV's first sample, so the default `--score-at 0`), with the
  front end and the same range, only where `pitch --help` mentions `--score` (otherwise a line
  says it is skipped);
- `aubio yinfft`: aubio.pitch("yinfft", 2048, 441, 44100), Hz, default tolerance; the estimate of
  hop i describes the window ending at sample (i+1)·441, so its time is that window's centre;
  aubio has no range, and no voicing decision here: yinfft's confidence is 0 on mid-range
  notes in aubio 0.4.9 (aubio/aubio#167), so only its silence gate (hz 0 below -90 dB) counts;
- `pYIN`: librosa.pyin(fmin, fmax, sr 44100, frame_length 2048, hop 441, center, fill_na=None)
  with fmin/fmax the instrument's range, voiced where its voiced_flag is;
- `pYIN 22.05 kHz`: the same on the audio resampled to librosa's own rate (librosa.resample,
  counted in its CPU time), frame_length 2048 (93 ms), hop 220. At 44.1 kHz half the white
  noise lies above 11 kHz and pYIN calls a 0 dB flute scale wholly unvoiced; at 22.05 kHz it
  hears 79 % of it.
pYIN's range is servoscore's family range widened by 60 cents (as servoscore widens it itself),
or 100–1000 Hz for the leads.

Prints markdown tables: pooled by condition (RPA50 per condition, onset RPA and held median on
the dry render, CPU); onset RPA, held median, RPA50v and RPA50 on frames >= 100 ms after a
note-on per condition; per instrument dry, at 0 dB and in reverb; the tuning offsets. --quick: 3
instruments, the scale only, dry and 0 dB, without the pYIN 22.05 kHz row (under a minute). --conditions runs a subset (dry
always). Skips (exit 0, a line saying why) when fluidsynth or the SoundFont is absent.
"""
import argparse, math, os, resource, shutil, subprocess, sys, tempfile, time, zlib

SF2 = "/usr/share/sounds/sf2/FluidR3_GM.sf2"
RATE = 44100
HOP_S = 0.010
TICKS_PER_S = 960  # ticks_per_beat 480 at the default tempo (120 a minute)
VOICED_AFTER_ONSET_S = 0.020
HELD_MIN_S, HELD_EDGE_S = 0.300, 0.100
ONSET_WINDOW_S = (0.030, 0.060)
LEAD_IN_S, TAIL_S = 0.5, 1.5
MARGIN_CENTS = 60.0

# The families' ranges, Hz, as engine/listen/src/lib.rs INSTRUMENT_FAMILIES has them (pYIN's range)
FAMILY_HZ = {
    "voice": (82.41, 1046.50), "violin": (196.00, 2637.02), "viola": (130.81, 1396.91),
    "cello": (65.41, 987.77), "flute": (261.63, 2093.00), "oboe": (233.08, 1760.00),
    "clarinet": (146.83, 1568.0), "bassoon": (58.27, 622.25), "saxophone": (103.83, 880.00),
    "trumpet": (164.81, 1046.50),
}
LEAD_HZ = (100.0, 1000.0)
INSTRUMENTS = [
    # (name, GM program, family or None, base MIDI note)
    ("violin", 40, "violin", 67),          # G4
    ("viola", 41, "viola", 60),            # C4
    ("cello", 42, "cello", 48),            # C3
    ("flute", 73, "flute", 72),            # C5
    ("oboe", 68, "oboe", 65),              # F4
    ("clarinet", 71, "clarinet", 58),      # B♭3
    ("bassoon", 70, "bassoon", 46),        # B♭2
    ("trumpet", 56, "trumpet", 60),        # C4
    ("soprano sax", 64, "saxophone", 63),  # E♭4
    ("voice oohs", 53, "voice", 57),       # A3
    ("saw lead", 81, None, 57),            # A3, --min-hz 100 --max-hz 1000
    ("square lead", 80, None, 60),         # C4, the same range
]
QUICK_INSTRUMENTS = ("violin", "cello", "flute")


def piece_notes(name):
    """(semitones from the base, onset s, sounding s) of a piece, before the lead-in."""
    out = []
    if name == "scale":
        steps = [0, 2, 4, 5, 7, 9, 11, 12, 11, 9, 7, 5, 4, 2, 0]
        out = [(s, 0.5 * i, 0.45) for i, s in enumerate(steps)]
    elif name == "sixteenths":
        chords = [(0, 4, 7, 4), (2, 5, 9, 5), (4, 7, 11, 7), (5, 9, 12, 9),
                  (4, 7, 11, 7), (2, 5, 9, 5), (0, 4, 7, 4), (-1, 2, 7, 2), (0, 4, 7, 12)]
        seq = [s for c in chords for s in c]
        out = [(s, 0.15 * i, 0.15) for i, s in enumerate(seq)]
    elif name == "tune":
        # Ode to Joy: (semitones, beats)
        tune = [(4, 1), (4, 1), (5, 1), (7, 1), (7, 1), (5, 1), (4, 1), (2, 1), (0, 1), (0, 1),
                (2, 1), (4, 1), (4, 1.5), (2, 0.5), (2, 2)]
        t = 0.0
        for s, beats in tune:
            out.append((s, t, 0.6 * beats * 0.9)); t += 0.6 * beats
    elif name == "repeated":
        out = [(0, 0.25 * i, 0.2) for i in range(8)] + [(7, 2.0 + 0.25 * i, 0.2) for i in range(8)]
    return out


PIECES = ["scale", "sixteenths", "tune", "repeated"]
CONDITIONS = ["dry", "20 dB", "10 dB", "0 dB", "reverb"]


def write_midi(path, program, base, notes):
    import mido
    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack(); mid.tracks.append(tr)
    tr.append(mido.MetaMessage("set_tempo", tempo=500000, time=0))
    tr.append(mido.Message("program_change", program=program, channel=0, time=0))
    ev = []
    for s, on, dur in notes:
        a = round((LEAD_IN_S + on) * TICKS_PER_S); b = round((LEAD_IN_S + on + dur) * TICKS_PER_S)
        ev.append((a, 1, base + s)); ev.append((b, 0, base + s))  # note-offs first at a tick
    ev.sort()
    now = 0
    for tick, kind, pitch in ev:
        msg = "note_on" if kind else "note_off"
        tr.append(mido.Message(msg, note=pitch, velocity=90 if kind else 0, channel=0, time=tick - now))
        now = tick
    tr.append(mido.MetaMessage("end_of_track", time=round(TAIL_S * TICKS_PER_S)))
    mid.save(path)


def read_midi_notes(path):
    """(MIDI pitch, on s, off s) read back from the file."""
    import mido
    notes, open_ = [], {}
    t = 0.0
    for msg in mido.MidiFile(path):
        t += msg.time
        if msg.type == "note_on" and msg.velocity > 0:
            open_[msg.note] = t
        elif msg.type in ("note_off", "note_on"):
            if msg.note in open_:
                notes.append((msg.note, open_.pop(msg.note), t))
    return sorted(notes, key=lambda n: n[1]), t


def truth_frames(notes, n_frames):
    """Per frame: MIDI pitch (nan when unvoiced), the index of the note (-1), time since its on."""
    import numpy as np
    pitch = np.full(n_frames, np.nan); since = np.full(n_frames, np.inf)
    held = np.zeros(n_frames, bool); onset = np.zeros(n_frames, bool)
    t = np.arange(n_frames) * HOP_S
    for p, on, off in notes:
        m = (t >= on + VOICED_AFTER_ONSET_S - 1e-9) & (t < off - 1e-9)
        pitch[m] = p; since[m] = t[m] - on
        if off - on >= HELD_MIN_S - 1e-9:
            held |= (t >= on + HELD_EDGE_S - 1e-9) & (t <= off - HELD_EDGE_S + 1e-9)
        onset |= (t >= on + ONSET_WINDOW_S[0] - 1e-9) & (t <= on + ONSET_WINDOW_S[1] + 1e-9) & m
    return pitch, held & ~np.isnan(pitch), onset, since >= 0.100


def render(midi, wav):
    p = subprocess.run(["fluidsynth", "-ni", "-R", "0", "-C", "0", "-F", wav, "-r", str(RATE), SF2, midi],
                       capture_output=True, text=True)
    if p.returncode != 0 or not os.path.exists(wav):
        raise RuntimeError(f"fluidsynth failed on {midi}: {p.stderr.strip()}")
    import soundfile as sf
    x, sr = sf.read(wav, dtype="float64", always_2d=True)
    assert sr == RATE
    return x.mean(axis=1)


def condition(x, cond, voiced_mask_samples, seed_key):
    import numpy as np
    if cond == "dry":
        return x
    if cond.endswith("dB"):
        snr = float(cond.split()[0])
        p_sig = float(np.mean(x[voiced_mask_samples] ** 2))
        rng = np.random.default_rng(zlib.crc32(f"{seed_key}/{snr}".encode()))
        return x + rng.standard_normal(len(x)) * math.sqrt(p_sig / 10 ** (snr / 10))
    if cond == "reverb":
        from scipy.signal import fftconvolve
        rng = np.random.default_rng(21)
        n = int(2.0 * RATE); t = np.arange(n) / RATE
        ir = rng.standard_normal(n) * np.exp(-math.log(1000) * t / 1.5)
        ir = np.concatenate([np.zeros(int(0.010 * RATE)), ir])
        wet = fftconvolve(x, ir)[: len(x)]
        wet *= math.sqrt(np.sum(x ** 2) / max(np.sum(wet ** 2), 1e-30))
        return x + wet
    raise ValueError(cond)


def write_wav(path, y):
    import soundfile as sf
    sf.write(path, y.astype("float32"), RATE, subtype="FLOAT")


# ---- trackers: each returns (times s, hz (0 = no guess), voiced bool, cpu s) --------------

def track_servoscore(exe, extra, wav, inst, ctx):
    import numpy as np
    out = wav + ".csv"
    name, program, family, base = inst
    rng = ["--instrument", family] if family else ["--min-hz", str(LEAD_HZ[0]), "--max-hz", str(LEAD_HZ[1])]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run([exe, "pitch", *extra(ctx), wav, "--csv", out, *rng],
                       capture_output=True, text=True)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"servoscore pitch failed on {wav}: {p.stderr.strip()}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    rows = [l.split(",") for l in open(out).read().splitlines()[1:] if l.strip()]
    t = np.array([float(r[0]) for r in rows]); hz = np.array([float(r[1]) for r in rows])
    return t, hz, hz > 0, cpu


def track_aubio(wav, y, inst, ctx):
    import aubio, numpy as np
    win, hop = 2048, 441
    sig = np.concatenate([y, np.zeros(win)]).astype(np.float32)
    c0 = time.process_time()
    po = aubio.pitch("yinfft", win, hop, RATE); po.set_unit("Hz")
    n = len(y) // hop + win // hop
    hz = np.zeros(n); conf = np.zeros(n)
    for i in range(n):
        hz[i] = po(sig[i * hop:(i + 1) * hop])[0]; conf[i] = po.get_confidence()
    cpu = time.process_time() - c0
    t = ((np.arange(n) + 1) * hop - win / 2) / RATE
    # yinfft's confidence is 0 on mid-range notes in aubio 0.4.9 (aubio/aubio#167): no voicing
    # decision but its silence gate (hz 0 below -90 dB)
    return t, hz, hz > 0, cpu


_PYIN_WARM = []


def pyin_warm_up():
    """One call before the first measured one: librosa compiles parts of pYIN on first use."""
    import librosa, numpy as np
    if not _PYIN_WARM:
        librosa.pyin(np.random.default_rng(0).standard_normal(RATE // 2), fmin=100, fmax=800, sr=RATE,
                     frame_length=2048, hop_length=441)
        _PYIN_WARM.append(1)


def track_pyin(wav, y, inst, ctx):
    import librosa, numpy as np
    fmin, fmax = ctx["range_hz"]
    pyin_warm_up()
    c0 = time.process_time()
    f0, vflag, _ = librosa.pyin(y, fmin=fmin, fmax=fmax, sr=RATE, frame_length=2048, hop_length=441,
                                center=True, fill_na=None)
    cpu = time.process_time() - c0
    t = np.arange(len(f0)) * 441 / RATE
    f0 = np.nan_to_num(f0, nan=0.0)
    return t, f0, vflag.astype(bool), cpu


def track_pyin_22k(wav, y, inst, ctx):
    """pYIN at librosa's own rate, 22.05 kHz (its frame_length 2048 is then 93 ms)."""
    import librosa, numpy as np
    fmin, fmax = ctx["range_hz"]
    pyin_warm_up()
    c0 = time.process_time()
    yy = librosa.resample(y, orig_sr=RATE, target_sr=22050)
    f0, vflag, _ = librosa.pyin(yy, fmin=fmin, fmax=fmax, sr=22050, frame_length=2048, hop_length=220,
                                center=True, fill_na=None)
    cpu = time.process_time() - c0
    t = np.arange(len(f0)) * 220 / 22050
    return t, np.nan_to_num(f0, nan=0.0), vflag.astype(bool), cpu


def servoscore_has_score(exe):
    p = subprocess.run([exe, "pitch", "--help"], capture_output=True, text=True)
    return "--score" in p.stdout


def make_trackers(exe):
    has_score = servoscore_has_score(exe)
    return [
        # (name, run function or None, why skipped)
        ("servoscore free", lambda w, y, i, c: track_servoscore(exe, lambda c: [], w, i, c), None),
        ("servoscore free --raw", lambda w, y, i, c: track_servoscore(exe, lambda c: ["--raw"], w, i, c), None),
        ("servoscore score-informed",
         (lambda w, y, i, c: track_servoscore(exe, lambda c: ["--score", c["midi"]], w, i, c)) if has_score else None,
         None if has_score else f"`{exe} pitch --help` does not mention --score"),
        ("aubio yinfft", track_aubio, None),
        ("pYIN", track_pyin, None),
        ("pYIN 22.05 kHz", track_pyin_22k, None),
    ]


# ---- scoring ------------------------------------------------------------------------------

def on_grid(t_est, hz_est, v_est, n_frames):
    """The estimate nearest each truth frame's time (within 5 ms), else no guess."""
    import numpy as np
    tg = np.arange(n_frames) * HOP_S
    hz = np.zeros(n_frames); v = np.zeros(n_frames, bool)
    if len(t_est) == 0:
        return hz, v
    order = np.argsort(t_est); t_est, hz_est, v_est = t_est[order], hz_est[order], v_est[order]
    j = np.clip(np.searchsorted(t_est, tg), 1, len(t_est) - 1)
    j = np.where(np.abs(t_est[j - 1] - tg) <= np.abs(t_est[j] - tg), j - 1, j)
    ok = np.abs(t_est[j] - tg) <= 0.005 + 1e-9
    hz[ok] = hz_est[j[ok]]; v[ok] = v_est[j[ok]]
    return hz, v


def cents_from(hz, midi_pitch):
    import numpy as np
    f_ref = 440.0 * 2 ** ((midi_pitch - 69) / 12)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = 1200 * np.log2(hz / f_ref)
    c[~(hz > 0)] = np.inf
    return c


def main():
    import numpy as np
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--servoscore", default="target/release/servoscore")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--keep", metavar="DIR")
    ap.add_argument("--trackers", help="a comma-separated subset of the trackers' names")
    ap.add_argument("--conditions", help="a comma-separated subset of " + ", ".join(CONDITIONS) +
                    " (dry is always run: the tuning offsets come from it)")
    args = ap.parse_args()
    if shutil.which("fluidsynth") is None or not os.path.exists(SF2):
        print(f"skipped: needs fluidsynth on PATH and {SF2} (Debian: fluidsynth fluid-soundfont-gm)")
        return 0
    if not os.path.exists(args.servoscore):
        print(f"no servoscore binary at {args.servoscore} (--servoscore PATH)"); return 2
    insts = [i for i in INSTRUMENTS if i[0] in QUICK_INSTRUMENTS] if args.quick else INSTRUMENTS
    pieces = ["scale"] if args.quick else PIECES
    conds = ["dry", "0 dB"] if args.quick else CONDITIONS
    if args.conditions:
        want = {c.strip() for c in args.conditions.split(",")} | {"dry"}
        bad = want - set(CONDITIONS)
        if bad:
            print(f"unknown conditions {sorted(bad)}; known: {CONDITIONS}"); return 2
        conds = [c for c in CONDITIONS if c in want]
    tmp = args.keep or tempfile.mkdtemp(prefix="pitch_sf_")
    os.makedirs(tmp, exist_ok=True)
    trackers = make_trackers(args.servoscore)
    for name, fn, why in trackers:
        if fn is None:
            print(f"{name}: skipped ({why})")
    trackers = [(n, f) for n, f, _ in trackers if f is not None]
    if args.quick and not args.trackers:
        trackers = [(n, f) for n, f in trackers if n != "pYIN 22.05 kHz"]
    if args.trackers:
        want = [t.strip() for t in args.trackers.split(",")]
        trackers = [(n, f) for n, f in trackers if n in want]
        if not trackers:
            print(f"no tracker among {want}"); return 2
    t_start = time.time()
    # results[tracker][inst][cond] = dict of arrays (cents before the offset) and counts
    res = {n: {i[0]: {} for i in insts} for n, _ in trackers}
    cpu = {n: [0.0, 0.0] for n, _ in trackers}
    audio_s = 0.0
    for inst in insts:
        name, program, family, base = inst
        lo, hi = FAMILY_HZ[family] if family else LEAD_HZ
        if family:
            lo, hi = lo * 2 ** (-MARGIN_CENTS / 1200), hi * 2 ** (MARGIN_CENTS / 1200)
        for piece in pieces:
            stem = os.path.join(tmp, f"{name.replace(' ', '_')}-{piece}")
            write_midi(stem + ".mid", program, base, piece_notes(piece))
            notes, _ = read_midi_notes(stem + ".mid")
            x = render(stem + ".mid", stem + ".render.wav")
            n_frames = int(len(x) / RATE / HOP_S) + 1
            pitch, held, onset, settled = truth_frames(notes, n_frames)
            smask = np.zeros(len(x), bool)
            for p_, on, off in notes:
                smask[int(on * RATE):int(off * RATE)] = True
            x = x * (0.1 / math.sqrt(float(np.mean(x[smask] ** 2))))  # -20 dBFS while notes sound
            for cond in conds:
                y = condition(x, cond, smask, f"{name}/{piece}")
                wav = f"{stem}.{cond.replace(' ', '')}.wav"
                write_wav(wav, y)
                audio_s += len(y) / RATE
                ctx = {"midi": stem + ".mid", "range_hz": (lo, hi)}
                for tname, fn in trackers:
                    t_e, hz_e, v_e, c = fn(wav, y, inst, ctx)
                    cpu[tname][0] += c; cpu[tname][1] += len(y) / RATE
                    hz, v = on_grid(np.asarray(t_e), np.asarray(hz_e), np.asarray(v_e), n_frames)
                    m = ~np.isnan(pitch)
                    cents = cents_from(hz[m], pitch[m])
                    d = res[tname][name].setdefault(cond, {"c": [], "v": [], "held": [], "onset": [], "p": [], "settled": []})
                    d["c"].append(cents); d["v"].append(v[m]); d["held"].append(held[m]); d["onset"].append(onset[m])
                    d["p"].append(pitch[m]); d["settled"].append(settled[m])
                if not args.keep:
                    os.remove(wav)
        print(f"  {name}: done ({time.time() - t_start:.0f} s)", file=sys.stderr)

    # tuning offsets per tracker and instrument, from the dry held frames
    offs = {}
    for tname, _ in trackers:
        for i in insts:
            d = res[tname][i[0]]["dry"]
            c = np.concatenate(d["c"])[np.concatenate(d["held"])]
            c = c[np.abs(c) <= 100]
            offs[(tname, i[0])] = float(np.median(c)) if len(c) else 0.0
            # the diagnostic: one offset per MIDI key (the SoundFont tunes each sample on its own)
            c = np.concatenate(d["c"]); h = np.concatenate(d["held"]); p = np.concatenate(d["p"])
            for key in np.unique(p[h]):
                ck = c[h & (p == key) & (np.abs(c) <= 100)]
                offs[(tname, i[0], key)] = float(np.median(ck)) if len(ck) else 0.0

    def stats(tname, inames, cond):
        cs, vs, hs, os_, ks, st = [], [], [], [], [], []
        for iname in inames:
            d = res[tname][iname].get(cond)
            if not d:
                continue
            o = offs[(tname, iname)]
            for c, v, h, on, p, sd in zip(d["c"], d["v"], d["held"], d["onset"], d["p"], d["settled"]):
                cs.append(np.abs(c - o)); vs.append(v); hs.append(h); os_.append(on); st.append(sd)
                ko = np.array([offs.get((tname, iname, k), o) for k in p[h]])
                ks.append(np.abs(c[h] - ko))
        e = np.concatenate(cs); v = np.concatenate(vs); h = np.concatenate(hs); on = np.concatenate(os_)
        ek = np.concatenate(ks); sd = np.concatenate(st)
        ok = e <= 50
        return {"n": len(e), "rpa": 100 * ok.mean(), "rpav": 100 * (ok & v).mean(), "settled": 100 * ok[sd].mean(),
                "onset": 100 * ok[on].mean() if on.any() else float("nan"), "n_onset": int(on.sum()),
                "held": float(np.median(e[h])) if h.any() else float("nan"), "n_held": int(h.sum()),
                "held_key": float(np.median(ek)) if len(ek) else float("nan")}

    inames = [i[0] for i in insts]
    f = lambda x: f"{x:.2f}"
    print(f"\nMaterial: {len(insts)} instruments x {len(pieces)} pieces x {len(conds)} conditions, "
          f"{audio_s:.0f} s of audio per tracker; run took {time.time() - t_start:.0f} s\n")
    s0 = stats(trackers[0][0], inames, conds[0])
    print(f"Pooled over {len(insts)} instruments ({s0['n']} truth-voiced frames per condition, "
          f"{s0['n_onset']} onset frames, {s0['n_held']} held frames). RPA50 %, onset RPA % and "
          f"held median cents on the dry render; CPU s per s of audio over all conditions:\n")
    print("| tracker | " + " | ".join(f"RPA50 {c}" for c in conds) +
          " | RPA 30–60 ms after onset | held median c | held median c, per-key offset | CPU s/s |")
    print("|---|" + "---|" * (len(conds) + 4))
    for tname, _ in trackers:
        ss = [stats(tname, inames, c) for c in conds]
        print(f"| {tname} | " + " | ".join(f(s["rpa"]) for s in ss) +
              f" | {f(ss[0]['onset'])} | {f(ss[0]['held'])} | {f(ss[0]['held_key'])} | {cpu[tname][0] / cpu[tname][1]:.4f} |")
    print("\nPooled, per condition: onset RPA % / held median cents / RPA50v % (voiced by the tracker too) / "
          "RPA50 on frames >= 100 ms after a note-on:\n")
    print("| tracker | " + " | ".join(conds) + " |")
    print("|---|" + "---|" * len(conds))
    for tname, _ in trackers:
        ss = [stats(tname, inames, c) for c in conds]
        print(f"| {tname} | " + " | ".join(f"{f(s['onset'])} / {f(s['held'])} / {f(s['rpav'])} / {f(s['settled'])}"
                                        for s in ss) + " |")
    for cond in [c for c in ("dry", "0 dB", "reverb") if c in conds]:
        print(f"\nPer instrument, {cond}: RPA50 % / onset RPA % / held median cents / the same with "
              f"per-key offsets:\n")
        print("| instrument | " + " | ".join(t for t, _ in trackers) + " |")
        print("|---|" + "---|" * len(trackers))
        for iname in inames:
            ss = [stats(t, [iname], cond) for t, _ in trackers]
            print(f"| {iname} | " + " | ".join(f"{f(s['rpa'])} / {f(s['onset'])} / {f(s['held'])} / {f(s['held_key'])}"
                                            for s in ss) + " |")
    print("\nTuning offsets (cents, median of each tracker on the dry held frames), applied before scoring:\n")
    print("| instrument | " + " | ".join(t for t, _ in trackers) + " |")
    print("|---|" + "---|" * len(trackers))
    for iname in inames:
        print(f"| {iname} | " + " | ".join(f"{offs[(t, iname)]:+.2f}" for t, _ in trackers) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
