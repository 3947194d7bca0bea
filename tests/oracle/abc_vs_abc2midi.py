#!/usr/bin/env python3
"""servoscore's ABC import against abc2midi, tune by tune (docs/import.md, "What was measured").

Usage: tests/oracle/abc_vs_abc2midi.py SERVOSCORE FILE.abc ...

For each file, up to its first three tunes: compile the tune with servoscore from the ABC file,
and from abc2midi's MIDI file (-NGUI) through servoscore's MIDI reader; compare each note's pitch
(allowing the octave shift of --transpose auto) and onset (from each file's first note) within
1 ms, aligned by pitch sequence. Prints the tunes compared, how many agree note for note, and
the share of notes that agree. Needs abc2midi (Debian: abcmidi) on PATH.

The figures in docs/import.md: the ABC files of music21's corpus (pip download music21, unzip
its music21/corpus), the first three tunes of every file:
  tests/oracle/abc_vs_abc2midi.py target/debug/servoscore $(find corpus -name "*.abc" | sort)
"""
import json, subprocess, sys, os, collections, difflib, tempfile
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
tot = match = tunes = same = 0; fail = collections.Counter()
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
        ka = [(p+shift, round(s*1000)) for p, s, _ in a]; kb = [(p, round(s*1000)) for p, s, _ in b]
        # onsets within 1 ms: quantise both to 1 ms and allow ±1 by matching on pitch with a tolerance pass
        sm = difflib.SequenceMatcher(None, [k[0] for k in ka], [k[0] for k in kb], autojunk=False)
        m = 0
        for blk in sm.get_matching_blocks():
            for i in range(blk.size):
                if abs(ka[blk.a+i][1] - kb[blk.b+i][1]) <= 1: m += 1
        n = max(len(a), len(b)); tot += n; match += m; same += (m == n)
print(f"tunes compared {tunes} (failed: {dict(fail)}); identical {same}; notes matched (pitch, onset ±1 ms) {match}/{tot} = {100*match/max(tot,1):.1f}%")

# As a check (.ci/run): ORACLE_MIN_NOTES (per cent of notes that must agree) and
# ORACLE_MIN_COMPARED (how many must have been compared) make a shortfall the exit status 1.
min_notes = float(os.environ.get("ORACLE_MIN_NOTES", "0"))
min_compared = int(os.environ.get("ORACLE_MIN_COMPARED", "0"))
share = 100 * match / max(tot, 1)
if share < min_notes or tunes < min_compared:
    print(f"FAILED: {share:.1f}% of notes agree over {tunes} compared; wanted at least {min_notes}% over {min_compared}")
    sys.exit(1)
