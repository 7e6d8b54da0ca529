"""Inputs for the NumPy 1.x argsort emulation tests (``metrics.legacy_sort``).

Every case is ``(pattern, n)`` and :func:`make_case` builds the same float64 array under any
Python 3 / NumPy (only ``random.Random`` and integer arithmetic), so golden permutations computed
by NumPy 1.23.5 in another environment can be compared with the emulation here.

Run as a script with NumPy 1.x to write the golden file::

    python tests/_legacy_sort_cases.py OUT.npz      # (with this repository on PYTHONPATH)

It stores, per case, the first 8 bytes of the SHA-256 of ``np.argsort(x)`` (int64,
little-endian), plus the full permutations of the shorter cases.
"""
from __future__ import annotations

import hashlib
import random
import sys

import numpy as np

PATTERNS = ("equal", "few", "ties", "random", "sorted_ties", "reversed_ties", "nan_zero",
            "adversary", "adversary_ties")

#: Lengths of the golden set: every length 1..3000 for the tie patterns that matter most, a
#: sparser grid for the others, and some large ones.
LARGE = (4096, 5000, 10007, 30000, 65536)


def golden_cases() -> list[tuple[str, int]]:
    cases = []
    for n in range(1, 3001):
        cases.append(("equal", n))
        cases.append(("few", n))
        if n <= 600 or n % 7 == 0:
            cases.append(("ties", n))
            cases.append(("random", n))
        if n <= 300 or n % 31 == 0:
            for p in ("sorted_ties", "reversed_ties", "nan_zero"):
                cases.append((p, n))
        if n % 97 == 0 or n in (17, 18, 33, 64, 100, 257, 1000):
            cases.append(("adversary", n))
            cases.append(("adversary_ties", n))
    for n in LARGE:
        for p in ("equal", "few", "ties", "random"):
            cases.append((p, n))
    cases.append(("adversary", 4096))
    cases.append(("adversary_ties", 4096))
    return cases


def make_case(pattern: str, n: int) -> np.ndarray:
    """The float64 input of case ``(pattern, n)``."""
    rng = random.Random(f"{pattern}:{n}")
    if pattern == "equal":
        v = [1.0] * n
    elif pattern == "few":
        v = [float(rng.randrange(3)) for _ in range(n)]
    elif pattern == "ties":
        k = max(1, n // 4)
        v = [float(rng.randrange(k)) / 7 for _ in range(n)]
    elif pattern == "random":
        v = [rng.random() for _ in range(n)]
    elif pattern == "sorted_ties":
        v = [float(i * 5 // n) for i in range(n)]
    elif pattern == "reversed_ties":
        v = [float((n - 1 - i) * 5 // n) for i in range(n)]
    elif pattern == "nan_zero":
        choices = [float("nan"), 0.0, -0.0, 1.0, float("inf"), -1.0]
        v = [rng.choice(choices) for _ in range(n)]
    elif pattern in ("adversary", "adversary_ties"):
        v = [float(x) for x in adversary_values(n)]
        if pattern == "adversary_ties":
            v = [float(int(x) // 2) for x in v]
    else:
        raise ValueError(pattern)
    return np.array(v, dtype=np.float64)


def adversary_values(n: int) -> list[int]:
    """Distinct values on which the introsort exhausts its depth budget (McIlroy's adversary:
    values stay undecided until compared; the pivot candidate is decided smallest)."""
    _introsort = _legacy_sort()._introsort

    val = [None] * n
    state = {"next": 0, "cand": None}

    def freeze(i):
        val[i] = state["next"]
        state["next"] += 1

    class Key:
        __slots__ = ("i",)

        def __init__(self, i):
            self.i = i

        def __lt__(self, other):
            x, y = self.i, other.i
            if val[x] is None and val[y] is None:
                freeze(x if x == state["cand"] else y)
            if val[x] is None:
                state["cand"] = x
            elif val[y] is None:
                state["cand"] = y
            vx = n + 1 if val[x] is None else val[x]
            vy = n + 1 if val[y] is None else val[y]
            return vx < vy

    _introsort([Key(i) for i in range(n)])
    for i in range(n):
        if val[i] is None:
            freeze(i)
    return val


def _legacy_sort():
    """``metrics.legacy_sort``, loaded from its file (so that this script also runs in an
    environment without the rest of ``metrics``' dependencies, e.g. a bare NumPy 1.23 venv)."""
    import importlib.util
    from pathlib import Path

    if "metrics.legacy_sort" in sys.modules:
        return sys.modules["metrics.legacy_sort"]
    path = Path(__file__).resolve().parent.parent / "metrics" / "legacy_sort.py"
    spec = importlib.util.spec_from_file_location("_legacy_sort_standalone", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def perm_hash(perm) -> bytes:
    return hashlib.sha256(np.asarray(perm, dtype="<i8").tobytes()).digest()[:8]


def write_golden(path: str) -> None:
    cases = golden_cases()
    hashes = np.zeros((len(cases), 8), dtype=np.uint8)
    short = []
    for k, (p, n) in enumerate(cases):
        perm = np.argsort(make_case(p, n))
        hashes[k] = np.frombuffer(perm_hash(perm), dtype=np.uint8)
        if n <= 64:
            short.append(perm.astype(np.int16))
    np.savez_compressed(
        path, patterns=np.array([p for p, _ in cases]), lengths=np.array([n for _, n in cases]),
        hashes=hashes, short_perms=np.concatenate(short) if short else np.zeros(0, np.int16),
        numpy_version=np.array(np.__version__))


if __name__ == "__main__":
    write_golden(sys.argv[1])
