"""Exact LRU reuse distances against a brute-force list-based LRU stack, on both engines."""

import numpy as np
import pytest

from ibao_cl.profiler import COLD, Cache, _jit, miss_ratio_curve, reuse_distances, reuse_histogram, simulate
from ibao_cl.profiler.reuse import stack_distances

ENGINES = ["numpy"] + (["compiled"] if _jit.AVAILABLE else [])


@pytest.fixture(params=ENGINES, autouse=True)
def engine(request, monkeypatch):
    """Run the test on one engine ("numpy", or "compiled" where numba is installed)."""
    monkeypatch.setattr(_jit, "ENGINE", "numpy" if request.param == "numpy" else "auto")
    return request.param


def reference_distances(lines):
    """Obviously correct: an explicit LRU stack, most recent first."""
    stack, out = [], []
    for line in lines:
        if line in stack:
            depth = stack.index(line)
            out.append(depth)
            stack.pop(depth)
        else:
            out.append(COLD)
        stack.insert(0, line)
    return np.array(out, dtype=np.int64)


def test_hand_built():
    np.testing.assert_array_equal(reuse_distances([1, 2, 3, 1]), [COLD, COLD, COLD, 2])
    np.testing.assert_array_equal(reuse_distances([5, 5, 5]), [COLD, 0, 0])
    np.testing.assert_array_equal(reuse_distances([1, 2, 1, 2, 3, 1]), [COLD, COLD, 1, 1, COLD, 2])
    np.testing.assert_array_equal(reuse_distances([]), [])


@pytest.mark.parametrize("alphabet", [1, 3, 17, 200])
def test_random_streams_match_reference(alphabet):
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 500))
        lines = rng.integers(0, alphabet, n) * 1_000_003  # sparse, large ids
        np.testing.assert_array_equal(reuse_distances(lines), reference_distances(lines.tolist()))


def test_streams_are_independent():
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 400))
        lines = rng.integers(0, 20, n)
        streams = rng.integers(0, 4, n)
        got = reuse_distances(lines, streams=streams)
        for s in range(4):
            sel = streams == s
            np.testing.assert_array_equal(got[sel], reference_distances(lines[sel].tolist()))


def test_histogram_bins():
    d = np.array([COLD, 0, 1, 2, 3, 4, 7, 8, COLD, 1000])
    h = reuse_histogram(d)
    assert h["accesses"] == 10 and h["cold"] == 2
    bounds = [(b["lo"], b["hi"], b["count"]) for b in h["bins"]]
    assert bounds[:5] == [(0, 0, 1), (1, 1, 1), (2, 3, 2), (4, 7, 2), (8, 15, 1)]
    assert bounds[-1] == (512, 1023, 1)
    assert sum(c for _, _, c in bounds) + h["cold"] == 10


def test_miss_ratio_curve_is_fully_associative_lru():
    rng = np.random.default_rng(7)
    lines = np.abs(np.cumsum(rng.integers(-4, 5, 3000))) % 97
    d = reuse_distances(lines)
    caps = [1, 2, 3, 5, 8, 16, 40, 64, 128]
    curve = miss_ratio_curve(d, caps)
    assert curve["capacity_lines"] == caps
    for c, ratio in zip(caps, curve["miss_ratio"]):
        misses = ~simulate(lines * 64, Cache(64, 64 * c, c))
        assert ratio == pytest.approx(misses.mean())
    default = miss_ratio_curve(d)
    assert default["capacity_lines"][0] == 1
    # beyond the largest distance only cold misses remain
    assert default["miss_ratio"][-1] == pytest.approx(np.unique(lines).size / lines.size)
    assert miss_ratio_curve(np.zeros(0, dtype=np.int64))["miss_ratio"] == [None]


def test_larger_stream_runs():
    rng = np.random.default_rng(3)
    lines = np.abs(np.cumsum(rng.integers(-50, 51, 200_000))) % 20_000
    d = reuse_distances(lines)
    finite = d[d != COLD]
    assert d.shape == lines.shape and finite.max() < 20_000
    # spot check a few accesses against the definition
    for i in rng.integers(0, lines.size, 20):
        prev = np.flatnonzero(lines[:i] == lines[i])
        want = COLD if prev.size == 0 else np.unique(lines[prev[-1] + 1:i]).size
        assert d[i] == want


def test_invalid_input():
    with pytest.raises(ValueError, match="lines"):
        reuse_distances([[1, 2]])
    with pytest.raises(ValueError, match="lines"):
        reuse_distances([-1])
    with pytest.raises(TypeError, match="lines"):
        reuse_distances([0.5])
    with pytest.raises(ValueError, match="streams"):
        reuse_distances([1, 2], streams=[0])
    with pytest.raises(ValueError, match="capacities"):
        miss_ratio_curve([0, 1], [0])


@pytest.mark.skipif(not _jit.AVAILABLE, reason="the compiled engine needs numba (the bench extra)")
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
def test_engines_agree(engine, monkeypatch):
    """The compiled Fenwick count and the NumPy wavelet matrix: identical distances, with and without streams."""
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 100_000))
        lines = rng.integers(0, int(rng.integers(1, 5000)), n) * (1 if seed % 3 else 2**40)
        streams = rng.integers(0, int(rng.integers(1, 70)), n) if seed % 2 else None
        out = []
        for name in ("numpy", "auto"):
            monkeypatch.setattr(_jit, "ENGINE", name)
            out.append(stack_distances(streams, lines))
        np.testing.assert_array_equal(out[0], out[1])
