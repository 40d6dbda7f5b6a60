"""Exact LRU reuse (stack) distances, their log2 histogram, and the miss-ratio curve.

The reuse distance of an access is the number of *distinct other* lines
touched since the previous access to the same line (``COLD``, i.e. infinity,
for a first touch).  A fully associative LRU cache of ``C`` lines hits an
access iff its distance is ``< C`` (Mattson et al., "Evaluation techniques
for storage hierarchies", IBM Systems Journal 9(2), 1970), so the curve
``miss_ratio(C) = #{d >= C} / N`` is exact for every capacity at once.
How (exact, offline, vectorised): access ``i`` to line ``L`` whose previous
access to ``L`` was ``p`` has distance ``#{j : p < j < i, prev(j) < p}`` (a
line in the window is counted once, at its first occurrence there), a 2-D
dominance count.  All of them are answered at once with a wavelet matrix over
``prev``: one stable partition by bit per level, top bit first, all
range-rank queries descending together; O(N log N) in NumPy, no per-access
Python loop.  Independent streams (cache sets, L1 instances) share one pass:
accesses are stably sorted by stream and values kept relative to the stream
start.  Immediate repeats (distance 0) are dropped first: that changes no
other distance.  Where numba is installed, uncapped distances come from a
compiled Fenwick-tree count instead (:func:`_fenwick_loop`; the same numbers):
for each access, the lines whose latest access lies between its line's
previous access and itself, O(N log N).
"""

from __future__ import annotations

import numpy as np

from .._checks import nonnegative_integers

from . import _jit
from ._jit import jit

INT_BITS = 63

COLD = np.iinfo(np.int64).max
"""Distance of a first touch (infinite): compares greater than any capacity."""


def reuse_distances(lines, *, streams=None) -> np.ndarray:
    """Exact LRU stack distance of every access of a line-address stream.

    Parameters
    ----------
    lines : array_like of int
        Line address (any non-negative integer id) of each access, in order.
    streams : array_like of int, optional
        Stream of each access (e.g. the L1 instance that sees it); distances
        are measured within each stream's own subsequence, as if each stream
        had its own cache.  Default: one stream.

    Returns
    -------
    int64 ndarray
        Distance per access; :data:`COLD` for first touches.
    """
    line = nonnegative_integers(lines, "lines")
    stream = None if streams is None else nonnegative_integers(streams, "streams")
    if stream is not None and stream.shape != line.shape:
        raise ValueError(f"streams must have one entry per access ({line.size}), got shape {stream.shape}")
    dist = stack_distances(stream, line)
    dist[dist < 0] = COLD
    return dist


def log2_bin(distances: np.ndarray) -> np.ndarray:
    """Histogram bin of each finite distance: 0 for d = 0, k for 2**(k-1) <= d < 2**k."""
    d = np.asarray(distances, dtype=np.int64)
    return np.frexp(d.astype(np.float64))[1].astype(np.int64)


def reuse_histogram(distances) -> dict:
    """Log2-binned histogram of reuse distances (JSON-ready).

    Returns
    -------
    dict
        ``{"accesses", "cold", "bins": [{"lo", "hi", "count"}, ...]}`` with
        bins [0, 0], [1, 1], [2, 3], [4, 7], ... up to the largest finite
        distance; ``cold`` counts first touches.
    """
    d = np.asarray(distances, dtype=np.int64)
    finite = d[d != COLD]
    counts = np.bincount(log2_bin(finite)) if finite.size else np.zeros(0, dtype=np.int64)
    bins = []
    for k, count in enumerate(counts):
        lo, hi = (0, 0) if k == 0 else (1 << (k - 1), (1 << k) - 1)
        bins.append({"lo": lo, "hi": hi, "count": int(count)})
    return {"accesses": int(d.size), "cold": int(d.size - finite.size), "bins": bins}


def miss_ratio_curve(distances, capacities=None) -> dict:
    """Miss ratio of a fully associative LRU cache against its capacity (in lines).

    Parameters
    ----------
    distances : int ndarray
        Reuse distances (:func:`reuse_distances`).
    capacities : array_like of int, optional
        Capacities in lines; default powers of two from 1 up to the first one
        above the largest finite distance (where only cold misses remain).

    Returns
    -------
    dict
        ``{"capacity_lines": [...], "miss_ratio": [...]}``; miss ratio at C =
        fraction of accesses with distance >= C (None for an empty stream).
    """
    d = np.asarray(distances, dtype=np.int64)
    finite = np.sort(d[d != COLD])
    if capacities is None:
        top = int(finite[-1]) + 1 if finite.size else 1
        capacities = [1 << k for k in range(max(top - 1, 0).bit_length() + 1)]
    caps = np.asarray(capacities, dtype=np.int64)
    if caps.ndim != 1 or (caps.size and caps.min() < 1):
        raise ValueError(f"capacities must be a 1-D list of positive line counts, got {capacities!r}")
    below = np.searchsorted(finite, caps, side="left")  # accesses with distance < C hit
    ratio = [None if d.size == 0 else float((d.size - b) / d.size) for b in below]
    return {"capacity_lines": [int(c) for c in caps], "miss_ratio": ratio}


# --- engine -------------------------------------------------------------


def bit_length(value: int) -> int:
    return int(value).bit_length()


def stable_order(keys: np.ndarray) -> np.ndarray:
    """Permutation that sorts non-negative int ``keys`` stably.

    Packs ``key << bits(N) | index`` into one int64 and uses ``np.sort``
    (SIMD, much faster than a stable argsort) when that fits in 63 bits.
    """
    n = keys.size
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    index_bits = bit_length(n - 1)
    top = int(keys.max())
    if bit_length(top) + index_bits > INT_BITS:
        return np.argsort(keys, kind="stable")
    packed = (keys.astype(np.int64) << index_bits) | np.arange(n, dtype=np.int64)
    packed.sort()
    return packed & ((1 << index_bits) - 1)


def previous_same(values: np.ndarray) -> np.ndarray:
    """Index of the previous element with the same value, or -1 (int64)."""
    n = values.size
    prev = np.full(n, -1, dtype=np.int64)
    if n < 2:
        return prev
    order = stable_order(values)
    sorted_values = values[order]
    same = sorted_values[1:] == sorted_values[:-1]
    prev[order[1:][same]] = order[:-1][same]
    return prev


def count_less_in_ranges(values: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
                         cap: int | None = None) -> np.ndarray:
    """For each query q: ``#{j in [lo[q], hi[q]) : values[j] < x[q]}`` (wavelet matrix).

    ``values`` and ``x`` are non-negative integers.  Memory is O(N + Q): the
    levels are built and queried in the same top-down pass, never stored.
    With ``cap``, a query stops once its count reaches ``cap`` (its result is
    then some value >= cap).
    """
    counts = np.zeros(lo.size, dtype=np.int64)
    if lo.size == 0 or values.size == 0:
        return counts
    levels = bit_length(max(int(values.max()), int(x.max())))
    index_type = np.int32 if values.size < 2**31 - 1 else np.int64
    value_type = np.uint16 if levels <= 16 else np.int32 if levels < 31 else np.int64
    cur = values.astype(value_type)
    spare = np.empty_like(cur)
    alive = np.flatnonzero(hi > lo)
    lo = lo[alive].astype(index_type)
    hi = hi[alive].astype(index_type)
    x = x[alive].astype(value_type)
    partial = np.zeros(alive.size, dtype=index_type)
    zeros_before = np.zeros(values.size + 1, dtype=index_type)
    for bit in range(levels - 1, -1, -1):
        is_zero = (cur & (1 << bit)) == 0
        np.cumsum(is_zero, dtype=index_type, out=zeros_before[1:])
        n_zeros = int(zeros_before[-1])
        z_lo = zeros_before.take(lo)
        z_hi = zeros_before.take(hi)
        x_one = (x & (1 << bit)) != 0
        # where x has a 1 here, every element with a 0 is smaller: count them and
        # follow the ones (positions n_zeros + ones before); else follow the zeros.
        np.add(partial, z_hi - z_lo, out=partial, where=x_one)
        lo -= z_lo
        lo += n_zeros
        np.copyto(lo, z_lo, where=~x_one)
        hi -= z_hi
        hi += n_zeros
        np.copyto(hi, z_hi, where=~x_one)
        np.compress(is_zero, cur, out=spare[:n_zeros])
        np.compress(~is_zero, cur, out=spare[n_zeros:])
        cur, spare = spare, cur
        # queries whose range emptied (or count reached cap) are final: drop them now and then
        still = hi > lo
        if cap is not None:
            still &= partial < cap
        n_still = int(np.count_nonzero(still))
        if n_still < 0.75 * still.size:
            done = ~still
            counts[alive[done]] = partial[done]
            alive, lo, hi, x, partial = alive[still], lo[still], hi[still], x[still], partial[still]
            if n_still == 0:
                break
    counts[alive] = partial
    return counts


def stack_distances(stream: np.ndarray | None, line: np.ndarray, *, cap: int | None = None) -> np.ndarray:
    """Exact LRU stack distance of every access, within its own stream.

    Parameters
    ----------
    stream : int ndarray or None
        Stream (cache set, cache instance) of each access; None: one stream.
    line : int ndarray
        Line identity of each access (any non-negative integers).
    cap : int, optional
        Only whether the distance is below ``cap`` matters (a cache of
        ``cap`` ways): an access whose window holds fewer than ``cap``
        accesses gets its window length (an upper bound, below ``cap``) and
        counting stops at ``cap``; so results are exact below ``cap`` and
        some value >= ``cap`` otherwise.

    Returns
    -------
    int64 ndarray
        Distance per access in the given order; -1 for a first touch.
    """
    n = line.size
    out = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return out
    if cap is None and _jit.enabled():
        return _stack_distances_compiled(stream, line)
    first = np.zeros(n, dtype=bool)  # first access of its stream, in stream order
    first[0] = True
    if stream is None:
        order = np.arange(n, dtype=np.int64)
        seq = line
    else:
        order = stable_order(stream)
        sorted_stream = stream[order]
        first[1:] = sorted_stream[1:] != sorted_stream[:-1]
        del sorted_stream
        seq = line[order]
    # an immediate repeat (same line twice in a row in its stream) has distance 0
    # and removing it leaves every other distance unchanged: drop those first.
    keep = first.copy()
    keep[1:] |= seq[1:] != seq[:-1]
    kept = np.flatnonzero(keep)
    del keep
    seq, first = seq[kept], first[kept]
    m = kept.size
    itype = np.int32 if m < 2**31 - 1 else np.int64
    index = np.arange(m, dtype=itype)
    start = np.maximum.accumulate(np.where(first, index, 0))  # stream start, compacted
    if stream is not None:
        seq = _with_stream(seq, np.cumsum(first, dtype=itype) - 1)
    del first
    prev = previous_same(seq).astype(itype)
    del seq
    dist = np.full(m, -1, dtype=np.int64)
    has_prev = prev >= 0
    window = index - prev - 1  # > 0 whenever has_prev (repeats were dropped)
    del index
    query = has_prev & (window >= (cap or 1))
    small = has_prev & ~query
    dist[small] = window[small]
    del small, window
    q = np.flatnonzero(query).astype(itype)
    del query
    values = np.where(has_prev, prev - start + 1, 0).astype(itype)
    del has_prev
    p = prev[q]
    x = p - start[q] + 1
    del prev
    dist[q] = count_less_in_ranges(values, p + 1, q, x, cap)
    del values, p, q, x, start
    full = np.zeros(n, dtype=np.int64)
    full[kept] = dist
    out[order] = full
    return out


def _stack_distances_compiled(stream: np.ndarray | None, line: np.ndarray) -> np.ndarray:
    """:func:`stack_distances` without ``cap``: previous accesses from a table or a sort, counts by a Fenwick tree."""
    dense = _stack_distances_dense(stream, line)  # all in one compiled pass where the line ids are dense
    if dense is not None:
        return dense
    if stream is None:
        return _fenwick_loop(previous_same(line))
    order = stable_order(stream)
    sorted_stream = stream[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = sorted_stream[1:] != sorted_stream[:-1]
    del sorted_stream
    seq = _with_stream(line[order], np.cumsum(first, dtype=np.int64) - 1)
    out = np.empty(line.size, dtype=np.int64)
    out[order] = _fenwick_loop(previous_same(seq))
    return out


def _stack_distances_dense(stream: np.ndarray | None, line: np.ndarray) -> np.ndarray | None:
    """Uncapped distances in one compiled pass; None where the (stream, line) table would be too sparse."""
    n = line.size
    width = int(line.max()) + 1
    n_streams = 1 if stream is None else int(stream.max()) + 1
    if n_streams > 4 * n + 1024 or n_streams * width > 8 * n + (1 << 22):
        return None
    stream = np.zeros(n, dtype=np.int64) if stream is None else np.ascontiguousarray(stream, dtype=np.int64)
    return _stack_loop(stream, np.ascontiguousarray(line, dtype=np.int64), n_streams, width)


@jit
def _fenwick_loop(prev):
    """dist[i] = #{j in (prev[i], i) : j is the latest access of its line before i}; -1 without a previous access."""
    n = prev.size
    tree = np.zeros(n + 1, np.int32)  # Fenwick tree over positions 1..n: 1 where a line's latest access is
    dist = np.empty(n, np.int64)
    for i in range(n):
        p = prev[i]
        if p < 0:
            dist[i] = -1
        else:
            total = 0
            k = i  # positions 1..i hold accesses 0..i-1
            while k > 0:
                total += tree[k]
                k &= k - 1
            k = p + 1
            while k > 0:
                total -= tree[k]
                k &= k - 1
            dist[i] = total
            k = p + 1
            while k <= n:
                tree[k] -= 1
                k += k & -k
        k = i + 1
        while k <= n:
            tree[k] += 1
            k += k & -k
    return dist


@jit
def counting_order(key, n_keys):
    """A stable counting sort of keys in [0, n_keys): the indices in key order, and where each key's run ends."""
    end = np.zeros(n_keys + 1, np.int64)
    for i in range(key.size):
        end[key[i] + 1] += 1
    for s in range(n_keys):
        end[s + 1] += end[s]
    order = np.empty(key.size, np.int64)
    for i in range(key.size):
        s = key[i]
        order[end[s]] = i
        end[s] += 1  # ends as the start of key s + 1
    return order, end


@jit
def _stack_loop(stream, line, n_streams, width):
    """Distances within each stream: a stable counting sort by stream, previous accesses from a table, Fenwick."""
    n = line.size
    order = counting_order(stream, n_streams)[0]
    last = np.full(n_streams * width, -1, np.int64)
    prev = np.empty(n, np.int64)
    for at in range(n):
        i = order[at]
        key = stream[i] * width + line[i]
        prev[at] = last[key]
        last[key] = at
    dist = _fenwick_loop(prev)
    out = np.empty(n, np.int64)
    for at in range(n):
        out[order[at]] = dist[at]
    return out


def _with_stream(seq: np.ndarray, stream_id: np.ndarray) -> np.ndarray:
    """Line ids made unique per stream (a line of another stream is another line)."""
    line_bits = bit_length(int(seq.max()))
    if line_bits + bit_length(int(stream_id[-1])) <= INT_BITS:
        return (stream_id.astype(np.int64) << line_bits) | seq.astype(np.int64)
    dense = np.searchsorted(np.unique(seq), seq)
    return stream_id.astype(np.int64) * (int(dense.max()) + 1) + dense


