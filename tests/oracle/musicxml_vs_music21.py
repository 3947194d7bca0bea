#!/usr/bin/env python3
"""servoscore's MusicXML import against music21's reading, file by file (docs/import.md).

Usage: tests/oracle/musicxml_vs_music21.py SERVOSCORE FILE.musicxml|FILE.mxl|@LIST ...

For each file: the score servoscore imports, with its ornaments and grace notes taken out (they
are played by servoscore's own rules, which music21 has no equivalent of), compiled; the part
(and staff) servoscore chooses by default (from the import's header; music21 splits a part on
two staves into two parts) and its voice (music21: that voice, else the measure's first, where a
measure has voices), tied notes as one, chords to their top note, grace notes left out of
music21's (it gives them no time). A fermata holds its note twice as long in servoscore
(a rest too, and a tied note's part it is on); music21's times are moved so. music21 expands the repeats (`expandRepeats`) and gives each
note's time in seconds from its tempo marks (`secondsMap`, 120 a minute where there is none, as
servoscore), at the sounding pitch (`toSoundingPitch`). The two note sequences are aligned by
MIDI pitch and the notes that agree counted in two ways (tests/oracle/agreement.py): locally
(pitch, and the interval to the next note both sides have within 1 ms) and in onset (pitch, and
the onset within 1 ms). Prints the files compared, how many agree note for note, both shares of
notes, and each file that does not agree with its first difference of each kind. Needs music21
(a venv: python3 -m venv v && v/bin/pip install music21).

As a check (.ci/run): ORACLE_MIN_NOTES is the per cent of notes that must agree locally,
ORACLE_MIN_ONSETS (optional) the per cent that must agree in onset, ORACLE_MIN_COMPARED how many
files must have been compared; a shortfall is exit status 1. ORACLE_MIN_NOTES takes the local
figure because it counts each difference once, where it is: one tempo or length read otherwise
early in a movement costs the onset figure every later note, so that figure says more about
where a file's first difference falls than about how many notes were read right. The local
figure still falls for every error the onset figure sees (a wrong length, pitch or tempo, a
section played on one side only), once per note it touches.

The figures in docs/import.md: every MusicXML file of music21's corpus (.mxl, .xml, .musicxml)
but three of every four Bach chorales, one file a line in LIST (names have spaces):
  { find corpus \( -name "*.mxl" -o -name "*.xml" -o -name "*.musicxml" \) -not -path "*/bach/*"
    find corpus/bach \( -name "*.mxl" -o -name "*.xml" -o -name "*.musicxml" \) | sort | awk 'NR % 4 == 0'
  } > LIST
  tests/oracle/musicxml_vs_music21.py target/debug/servoscore @LIST
"""
import json, os, subprocess, sys, re, collections, tempfile, warnings
warnings.filterwarnings("ignore")
from music21 import converter, chord, harmony, note as m21note
from agreement import compare, threshold_failure

TMP = tempfile.mkdtemp()
# Files whose repeats music21 could not expand (its ExpanderException: "badly formed repeats").
unexpanded = set()
S = sys.argv[1]; files = []
for a in sys.argv[2:]:
    # @LIST: the files named in LIST, one a line (names with spaces).
    files += [l.rstrip("\n") for l in open(a[1:]) if l.strip()] if a.startswith("@") else [a]

def ours(f):
    p = subprocess.run([S, "import", f], capture_output=True, text=True)
    if p.returncode != 0:
        return None, p.stderr.strip().splitlines()[-1:]
    m = re.search(r"% Imported from part (\d+) of .*? \(([^:)]+)(?::[^\n]*)?\), voice ([^,.\n]+)(?:, staff (\d+))?\.", p.stdout)
    part = (int(m.group(1)) - 1, m.group(2), m.group(4), m.group(3)) if m else (0, None, None, "1")
    # Ornaments and grace notes aside: music21 plays neither, servoscore plays a trill as notes
    # and a grace note in the time of the note after it (docs/score-language.md §14–15), by
    # design. The imported score without them is compiled.
    text = re.sub(r"\\(trill|prall|mordent|turn)\b", "", p.stdout)
    text = re.sub(r"\\(acciaccatura|appoggiatura)\s+(\{[^}]*\}|\S+)", "", text)
    plain = os.path.join(TMP, "imported.score")
    with open(plain, "w") as out:
        out.write(text)
    p = subprocess.run([S, "compile", plain, "--transpose", "auto", "--format", "json"], capture_output=True, text=True)
    if p.returncode != 0:
        return None, [l for l in p.stderr.splitlines() if l.startswith("error")][:1]
    d = json.loads(p.stdout)
    # Grace notes (and the notes they take time from) are told by the score's \acciaccatura /
    # \appoggiatura: servoscore's JSON notes carry the line and column; keep all, mark none.
    ns = [(round(n["midi"]), n["start_s"]) for n in d["notes"]]
    # --transpose auto moves by octaves: undo it from the first note's octave against the file.
    return (part, ns, d.get("transposed_by", 0)), None

def theirs(f, chosen):
    place, pid, staff, voice = chosen
    s = converter.parse(f)
    parts = list(s.parts)
    # music21 splits a part on several staves into parts "P1-Staff1", "P1-Staff2".
    wanted = [f"{pid}-Staff{staff}", pid] if staff else [pid]
    part = next((p for w in wanted for p in parts if p.id == w), None)
    if part is None:
        if place >= len(parts):
            return []
        part = parts[place]
    # The voice servoscore read: where a measure has voices, music21 keeps them as Voice
    # streams (flatten() then forgets which a note was in); keep the one with servoscore's
    # voice number, else the measure's first, and take the others out. An exporter's hidden
    # voice (the notes of a trill written out for playback, print-object="no") goes with them.
    for measure in list(part.recurse().getElementsByClass("Measure")):
        voices = list(measure.voices)
        if voices:
            keep = next((v for v in voices if str(v.id) == voice), voices[0])
            for v in voices:
                if v is not keep:
                    measure.remove(v)
    # What the part sounds: a transposing instrument's (or an octave-transposing voice's)
    # written notes moved by its <transpose>, as servoscore reads them.
    try:
        part = part.toSoundingPitch()
    except Exception:
        pass
    try:
        part = part.expandRepeats()
    except Exception as e:
        # Compared unexpanded, and said so in the file's line.
        unexpanded.add(f)
    out = []
    for el in part.flatten().secondsMap:
        e = el["element"]
        # Chord symbols (harmony) are not notes of the part.
        if isinstance(e, harmony.ChordSymbol):
            continue
        if isinstance(e, (m21note.Note, chord.Chord)) and e.duration.isGrace:
            continue
        if isinstance(e, m21note.Note):
            pitch = e.pitch.midi
        elif isinstance(e, chord.Chord):
            pitch = max(p.midi for p in e.pitches)
        elif isinstance(e, m21note.Rest):
            # A rest is no note, but servoscore holds one with a fermata too (r8\fermata).
            pitch = None
        else:
            continue
        fermata = any(type(x).__name__ == "Fermata" for x in e.expressions)
        if pitch is None and not fermata:
            continue
        out.append((pitch, el["offsetSeconds"], e, el["durationSeconds"] if fermata else 0.0))
    kept = []
    for pitch, t, e, hold in out:
        tie = e.tie.type if getattr(e, "tie", None) is not None else None
        kept.append((pitch, t, hold, tie))
    kept.sort(key=lambda x: x[1])
    # A note after a tie's start at the same pitch continues it, whether or not its own tie
    # says so (<tie type="start"/> alone is enough for servoscore and for the standard). A
    # fermata on a tied note's later part holds that part (servoscore's `e2.~ e\fermata`).
    joined = []
    for k in kept:
        if k[0] is None:
            joined.append(k)
            continue
        if joined and joined[-1][3] in ("start", "continue") and joined[-1][0] == k[0]:
            joined[-1] = (joined[-1][0], joined[-1][1], joined[-1][2] + k[2], k[3])
            continue
        joined.append(k)
    kept = [(p, t, h) for p, t, h, _ in joined]
    # servoscore holds a note with a fermata twice its length (docs/score-language.md §15):
    # the notes after it come that much later.
    shifted, extra, held_at = [], 0.0, None
    for pitch, t, hold in kept:
        if held_at is not None and t > held_at[0] + 1e-9:
            extra += held_at[1]; held_at = None
        if pitch is not None:
            shifted.append((pitch, t + extra))
        if hold > 0 and (held_at is None or hold > held_at[1]):
            held_at = (t, hold)
    kept = shifted
    # A chord's notes at one time: the top.
    merged = []
    for pitch, t in kept:
        if merged and abs(merged[-1][1] - t) < 1e-9:
            merged[-1] = (max(merged[-1][0], pitch), t)
        else:
            merged.append((pitch, t))
    return merged

files_compared = same = total = matched = local = 0
failed = collections.Counter(); differ = []
for f in files:
    got, why = ours(f)
    if got is None:
        failed["servoscore: " + (why[0][:80] if why else "?")] += 1; continue
    part, a, moved = got
    a = [(p - moved, t) for p, t in a]
    try:
        b = theirs(f, part)
    except Exception as e:
        failed["music21: " + type(e).__name__] += 1; continue
    files_compared += 1
    n, m, l, first, first_local = compare(a, b)
    total += n; matched += m; local += l
    if m == n and l == n:
        same += 1
    else:
        note = "; music21 could not expand its repeats" if f in unexpanded else ""
        differ.append(f"{f}: local {l}/{n}, onset {m}/{n}; servoscore {len(a)} notes, music21 {len(b)}; "
                      f"first local difference {first_local}; first onset difference {first}{note}")
share = 100 * local / max(total, 1); onsets = 100 * matched / max(total, 1)
print(f"files compared {files_compared} (not compared: {dict(failed)}); identical {same}; "
      f"notes that agree locally (pitch, interval to the next paired note ±1 ms) {local}/{total} = {share:.1f}%; "
      f"in onset (pitch, onset ±1 ms) {matched}/{total} = {onsets:.1f}%")
for d in differ:
    print("  " + d)

verdict = threshold_failure(share, onsets, files_compared, os.environ)
if verdict:
    print(verdict)
    sys.exit(1)
