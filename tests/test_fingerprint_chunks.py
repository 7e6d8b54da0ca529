"""Fingerprints hashed a chunk of lines at a time (``fingerprint._digest_sorted``) equal the
definition: every line made, all sorted, hashed at once."""
from __future__ import annotations

from hypothesis import example, given, settings, strategies as st

import posebench.scoring.fingerprint as fp

#: few letters: many equal prefixes (ties across chunk bounds), prefix-like ids ("a", "a1")
TEXT = st.text(alphabet=st.sampled_from(["a", "b", "\x01", "/", "é", "1"]), max_size=3)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(TEXT, TEXT, TEXT), max_size=40), st.integers(1, 5),
       st.sampled_from([None, "header/1"]), st.booleans())
@example(rows=[("a", "a", "b"), ("a", "a", "a")], chunk=1, header=None, tab=False)
def test_chunked_digest_is_the_sorted_digest(rows, chunk, header, tab):
    if tab and rows:  # a tab inside an id: the all-lines path
        rows = [(rows[0][0] + "\t", *rows[0][1:]), *rows[1:]]
    ids = [r[0] for r in rows]
    cats = [r[1] for r in rows]
    rests = [r[2] for r in rows]

    def lines_of(idx):
        return [f"{ids[i]}\t{cats[i]}\t{rests[i]}" for i in idx]

    want = fp._digest(header, sorted(lines_of(range(len(rows)))))
    old = fp._CHUNK
    fp._CHUNK = chunk  # chunks of a few lines: groups of equal prefixes span chunk bounds
    try:
        got = fp._digest_sorted(header, ids, cats, lines_of)
    finally:
        fp._CHUNK = old
    assert got == want
