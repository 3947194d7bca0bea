#!/usr/bin/env python3
"""servoscore's ABC import against abc2midi, tune by tune (docs/import.md, "What was measured").

Usage: tests/oracle/abc_vs_abc2midi.py SERVOSCORE FILE.abc ...

For each file, up to its first three tunes: compile the tune with servoscore from the ABC file,
and from abc2midi's MIDI file (-NGUI) through servoscore's MIDI reader; align the two note
sequences by pitch (allowing the octave shift of --transpose auto) and count the notes that
agree in two ways (tests/oracle/agreement.py): locally (pitch, and the interval to the next note
both sides have within 1 ms) and in onset (pitch, and the onset from each file's first note
within 1 ms). Prints the tunes compared, how many agree note for note, both shares of notes, and
each tune that differs with its first local difference. Needs abc2midi (Debian: abcmidi) on
PATH.

As a check (.ci/run): ORACLE_MIN_NOTES is the per cent of notes that must agree locally,
ORACLE_MIN_ONSETS (optional) the per cent that must agree in onset, ORACLE_MIN_COMPARED how many
tunes must have been compared; a shortfall is exit status 1. ORACLE_MIN_NOTES takes the local
figure because it counts each difference once, where it is: a length that differs in bar 2
costs the onset figure every later note of the tune, so the onset figure mostly says how early
in a tune its first difference falls, and a threshold on it moves with the sample rather than
with the importer. The local figure still falls for every kind of error the onset figure sees
(a wrong length, pitch, tempo, a note or a section played on one side only), once per note it
touches.

The figures in docs/import.md: the ABC files of music21's corpus (pip download music21, unzip
its music21/corpus), the first three tunes of every file:
  tests/oracle/abc_vs_abc2midi.py target/debug/servoscore $(find corpus -name "*.abc" | sort)
"""
import json, subprocess, sys, os, collections, tempfile
from agreement import compare, threshold_failure
TMP = tempfile.mkdtemp()
S = sys.argv[1]; files = sys.argv[2:]
def notes(args):
    p = subprocess.run([S, "compile", *args, "--transpose", "auto", "--format", "json"], capture_output=True, text=True)
    if p.returncode != 0: return None
    d = json.loads(p.stdout)
    ns = [(round(n["midi"]), n["start_s"], n["duration_s"]) for n in d["notes"]]
    if not ns: return ns
    t0 = ns[0][1]
    return [(p_, s - t0, dd) for p_, s, dd in ns]
tot = match = local = tunes = same = 0; fail = collections.Counter(); differ = []
for f in files:
    for x in [l[2:].strip() for l in open(f, encoding="latin-1") if l.startswith("X:")][:3]:
        mid = os.path.join(TMP, "tune.mid")
        if os.path.exists(mid): os.remove(mid)
        # abc2midi swings a tune whose R: says hornpipe (a performance convention, not the
        # notation): give it the file without R: lines.
        plain = mid + ".abc"
        with open(f, encoding="latin-1") as src, open(plain, "w", encoding="latin-1") as dst:
            dst.write("".join(l for l in src if not l.startswith("R:")))
        subprocess.run(["abc2midi", plain, x, "-o", mid, "-NGUI"], capture_output=True)
        if not os.path.exists(mid): fail["abc2midi wrote no file"] += 1; continue
        a = notes([f, "--tune", x]); b = notes([mid])
        if a is None or b is None: fail["abc" if a is None else "mid"] += 1; continue
        tunes += 1
        shift = (b[0][0] - a[0][0]) if a and b and (b[0][0]-a[0][0]) % 12 == 0 else 0
        n, m, l, _, first = compare([(p + shift, s) for p, s, _ in a], [(p, s) for p, s, _ in b])
        tot += n; match += m; local += l; same += (m == n and l == n)
        if l < n or m < n:
            differ.append(f"{f} X:{x}: local {l}/{n}, onset {m}/{n}; servoscore {len(a)} notes, "
                          f"abc2midi {len(b)}; first local difference (index, (pitch, ms) each) {first}")
share = 100 * local / max(tot, 1); onsets = 100 * match / max(tot, 1)
print(f"tunes compared {tunes} (failed: {dict(fail)}); identical {same}; notes that agree locally "
      f"(pitch, interval to the next paired note ±1 ms) {local}/{tot} = {share:.1f}%; in onset (pitch, onset ±1 ms) "
      f"{match}/{tot} = {onsets:.1f}%")
for d in differ:
    print("  " + d)

verdict = threshold_failure(share, onsets, tunes, os.environ)
if verdict:
    print(verdict)
    sys.exit(1)
