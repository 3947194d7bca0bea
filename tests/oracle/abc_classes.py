#!/usr/bin/env python3
"""The ABC tunes where servoscore and abc2midi differ, sorted into classes by taking each known
difference out of both inputs in turn (docs/import.md, "ABC: what was measured").

Usage: tests/oracle/abc_classes.py SERVOSCORE FILE.abc ...

For each file, up to its first three tunes (as tests/oracle/abc_vs_abc2midi.py): the notes that
agree locally (tests/oracle/agreement.py) with the file as it is, then with one more rewrite of
the same text given to both readers at each step, cumulatively:

  1. the invisible bar line [|] (ABC 2.1, 4.8) written | (abc2midi takes [|] for a chord, says
     "Malformed note", and crushes what follows into chords);
  2. a Q: with no beat (Q:80) written Q:1/4=80, abc2midi's reading (servoscore's is 80 of L);
  3. decorations on either note of a broken rhythm taken out ((f>.e) becomes (f>e), .g>f
     becomes g>f: abc2midi plays the pair even when either note is decorated);
  4. chords written as their last note, the top one as chords are written ([A2c2] becomes c2:
     abc2midi starts a chord's notes 10 ms apart, so its MIDI file reads as separate notes);
  5. ornaments taken out (T ~ M P, !trill! !roll! !mordent! !turn! and their kin: abc2midi
     starts a trill on the note above, servoscore on the note);
  6. grace notes taken out ({g}, {/g}: abc2midi crushes an acciaccatura to 10 ms, servoscore
     gives each grace note a quarter of L);
  7. fermatas taken out (H, !fermata!: servoscore holds the note twice as long, abc2midi not);
  8. navigation marks taken out (!D.C.! !D.S.! !fine! !coda! !segno! O S: servoscore jumps,
     abc2midi plays a tune straight through).

A step's gain is how many fewer notes differ after it (a note two classes touch counts at the
first of them, so the gains depend on the order). Prints each step's figure and gain, then each
tune that still differs after the last step. The rewrites touch tune bodies only (not header
fields, comments, quoted strings or inline fields), but for step 2's Q: lines.

The figures in docs/import.md: the ABC files of music21's corpus, as for abc_vs_abc2midi.py:
  tests/oracle/abc_classes.py target/debug/servoscore $(find corpus -name "*.abc" | sort)
"""
import json, os, re, subprocess, sys, tempfile
from agreement import compare

TMP = tempfile.mkdtemp()
S = sys.argv[1]; files = sys.argv[2:]
FIELD = re.compile(r"^[A-Za-z+]:")
PROTECT = re.compile(r'("[^"]*"|\[[A-Za-z]:[^\]]*\]|%.*$)')
ORNAMENTS = re.compile(r"[T~MP]|!(?:trill|trill\(|trill\)|roll|mordent|lowermordent|uppermordent|"
                       r"pralltriller|turn|invertedturn|turnx|invertedturnx|shake)!")

def body(fn):
    def rewrite(line):
        if FIELD.match(line) or line.startswith("%"):
            return line
        parts = PROTECT.split(line)
        return "".join(p if i % 2 else fn(p) for i, p in enumerate(parts))
    return rewrite

def after_broken(line):
    # Past chord symbols and annotations ("4") too: (c>"4".e) becomes (c>"4"e).
    if FIELD.match(line) or line.startswith("%"):
        return line
    keep_quotes = lambda m: m.group(1) + "".join(re.findall(r'"[^"]*"', m.group(2)))
    line = re.sub(r'([<>]+)((?:"[^"]*"|\.|![^!]*!|[~HLMOPSTuv])+)', keep_quotes, line)
    # And before the first note of the pair: .g>f becomes g>f.
    return re.sub(r"(?:\.|![^!]*!|[~HLMOPSTuv])+([=^_]*[A-Ga-g][,']*[0-9/]*[<>])", r"\1", line)

CHORD = re.compile(r"\[((?:[=^_]*[A-Ga-g][,']*[0-9/]*[ -]*)+)\]([0-9/]*)")
NOTE = re.compile(r"[=^_]*[A-Ga-g][,']*[0-9/]*")

def last_note(m):
    # [A2c2] becomes c2, [Ac]2 becomes c2: the top note, as written low to high.
    return NOTE.findall(m.group(1))[-1] + m.group(2)

def tempo(line):
    return re.sub(r"^Q:\s*(\d+)\s*$", r"Q:1/4=\1", line)

STEPS = [
    ("as written", lambda l: l),
    ("invisible bar lines [|] written |", body(lambda s: s.replace("[|]", "|"))),
    ("Q: with no beat read as quarters", tempo),
    ("decorations on a broken pair out", after_broken),
    ("chords to their last note", body(lambda s: CHORD.sub(last_note, s))),
    ("ornaments out", body(lambda s: ORNAMENTS.sub("", s))),
    ("grace notes out", body(lambda s: re.sub(r"\{[^}]*\}", "", s))),
    ("fermatas out", body(lambda s: re.sub(r"H|!fermata!|!invertedfermata!", "", s))),
    ("jumps out", body(lambda s: re.sub(r"!(?:D\.C\.|D\.S\.|dacapo|dalsegno|fine|coda|segno|"
                                           r"D\.C\.alfine|D\.C\.alcoda|D\.S\.alfine|D\.S\.alcoda)!|[OS]", "", s))),
]

def notes(args):
    p = subprocess.run([S, "compile", *args, "--transpose", "auto", "--format", "json"], capture_output=True, text=True)
    if p.returncode != 0:
        return None
    ns = [(round(n["midi"]), n["start_s"]) for n in json.loads(p.stdout)["notes"]]
    return [(q, t - ns[0][1]) for q, t in ns] if ns else ns

def local(lines, x):
    src = os.path.join(TMP, "tune.abc"); mid = os.path.join(TMP, "tune.mid")
    with open(src, "w", encoding="latin-1") as out:
        out.write("\n".join(l for l in lines if not l.startswith("R:")) + "\n")
    if os.path.exists(mid):
        os.remove(mid)
    subprocess.run(["abc2midi", src, x, "-o", mid, "-NGUI"], capture_output=True)
    a = notes([src, "--tune", x]) if os.path.exists(mid) else None
    b = notes([mid]) if a is not None else None
    if a is None or b is None:
        return None
    shift = (b[0][0] - a[0][0]) if a and b and (b[0][0] - a[0][0]) % 12 == 0 else 0
    n, _, l, _, first = compare([(p + shift, t) for p, t in a], b)
    return n, l, first

totals = [[0, 0] for _ in STEPS]; left = []
for f in files:
    lines = open(f, encoding="latin-1").read().split("\n")
    for x in [l[2:].strip() for l in lines if l.startswith("X:")][:3]:
        text = lines; results = []
        for _, fn in STEPS:
            text = [fn(l) for l in text]
            results.append(local(text, x))
            if results[0] is not None and results[0][0] == results[0][1]:
                # Identical as written: no step is asked about it.
                results *= len(STEPS)
                break
        if results[0] is None or any(r is None for r in results):
            continue
        for k, (n, l, _) in enumerate(results):
            totals[k][0] += n; totals[k][1] += l
        n, l, first = results[-1]
        if l < n:
            left.append(f"{f} X:{x}: {n - l} of {n} notes differ after every step; first {first}")
prev = None
for (name, _), (n, l) in zip(STEPS, totals):
    # A step that takes notes out (ornaments, grace notes) changes the count: its gain is how
    # many fewer notes differ.
    gain = "" if prev is None else f" ({prev - (n - l)} fewer)"
    print(f"{name}: {l}/{n} = {100 * l / max(n, 1):.2f}% agree locally, {n - l} differ{gain}")
    prev = n - l
print(f"{len(left)} tunes still differ:")
for line in left:
    print("  " + line)
