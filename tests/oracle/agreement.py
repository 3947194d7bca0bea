"""The two figures both oracle scripts print (tests/oracle/abc_vs_abc2midi.py,
tests/oracle/musicxml_vs_music21.py), from two note sequences, servoscore's and the oracle's.

Each side is a list of (MIDI pitch, onset in seconds). The two are aligned by pitch sequence
(difflib's longest matching blocks); a note of one side that is in no block has no partner and
agrees with nothing. Each note is counted once, out of the longer side's count:

- absolute: a paired note whose onset (from each side's first note) is the partner's within
  1 ms. One length that differs early moves every later onset, so every later note counts as
  wrong: this figure says where a piece stays in step, not how many notes are right.
- local: a paired note whose interval to the next paired note (the next note both sides have)
  is the partner's within 1 ms; the last pair agrees. One length that differs counts once, at
  the note it belongs to; a note (or a section) played in one side only counts once per note,
  and once more where its time moves the paired note before it.

Onsets are compared in whole milliseconds (rounded), as the absolute figure always was, so a
MIDI file's tick (about 1 ms at 120 a minute) does not count as a difference.
"""
import difflib


def compare(a, b):
    """(notes, absolute agreements, local agreements, first absolute difference, first local
    difference) for two lists of (pitch, onset_s). A difference is (index in a, a's note, b's)."""
    ka = [(p, round(t * 1000)) for p, t in a]
    kb = [(p, round(t * 1000)) for p, t in b]
    sm = difflib.SequenceMatcher(None, [k[0] for k in ka], [k[0] for k in kb], autojunk=False)
    pairs = [(blk.a + k, blk.b + k) for blk in sm.get_matching_blocks() for k in range(blk.size)]
    absolute = local = 0
    first_abs = first_local = None
    for n, (i, j) in enumerate(pairs):
        if abs(ka[i][1] - kb[j][1]) <= 1:
            absolute += 1
        elif first_abs is None:
            first_abs = (i, ka[i], kb[j])
        if n + 1 == len(pairs):
            ok = True
        else:
            i2, j2 = pairs[n + 1]
            ok = abs((ka[i2][1] - ka[i][1]) - (kb[j2][1] - kb[j][1])) <= 1
        if ok:
            local += 1
        elif first_local is None:
            first_local = (i, ka[i], kb[j])
    return max(len(ka), len(kb)), absolute, local, first_abs, first_local


def threshold_failure(local_share, absolute_share, compared, env):
    """The check's verdict (None: passed) for ORACLE_MIN_NOTES (per cent, the local figure),
    ORACLE_MIN_ONSETS (per cent, the absolute figure) and ORACLE_MIN_COMPARED."""
    min_notes = float(env.get("ORACLE_MIN_NOTES", "0"))
    min_onsets = float(env.get("ORACLE_MIN_ONSETS", "0"))
    min_compared = int(env.get("ORACLE_MIN_COMPARED", "0"))
    if local_share < min_notes or absolute_share < min_onsets or compared < min_compared:
        return (f"FAILED: {local_share:.1f}% of notes agree locally and {absolute_share:.1f}% in "
                f"onset over {compared} compared; wanted at least {min_notes}% locally, "
                f"{min_onsets}% in onset, over {min_compared}")
    return None
