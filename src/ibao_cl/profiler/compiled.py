"""Compiled (numba) paths of the profiler's exact LRU replay and its report, with the NumPy code as the fallback.

The NumPy engine (``cache``, ``reuse``, ``issue``) answers every question
with sorts and prefix scans, no per-access Python loop.  Where numba is
installed (``pip install "ibao_cl[bench]"``) the same answers come from plain
loops compiled with it, several times faster:

* :func:`lru_lines` replays line accesses through set-associative LRU sets
  directly: each set holds ``ways`` (line, last use, valid sectors) slots; an
  access hits iff its line is in its set; a miss fills the slot used longest
  ago (an empty one first).  That is the definition of LRU, which the
  NumPy engine evaluates as a per-set stack distance below ``ways``
  (Mattson et al. 1970): both give the same hits and the same missed sectors.
* :func:`hierarchy` does so for L1 and, on each L1 miss, L2 in one pass.
* :func:`issue_keys`, :func:`coalesce` and :func:`unit_outcomes` are one
  pass each over the trace, its sorted issue-order keys and the L1 fill
  units, computing what ``issue._sort_keys``, ``issue._coalesce`` and
  ``issue._unit_outcomes`` compute (texel addresses come from a table that
  the layout code itself fills, so no layout is written twice).
* :func:`stack_distances` counts, for each access, the lines whose latest
  access lies between its line's previous access and itself -- the distinct
  lines in between -- with a Fenwick tree (O(N log N)), the streams taken
  apart by a counting sort and previous accesses found in a table.
* :func:`decode_trace` (two passes over the raw trace buffer: count, fill),
  :func:`label_sums` (one pass over the requests, one over the fetch
  groups), :func:`unique_lines_per_group` (requests by a counting sort by
  work-group, lines marked in a table) and :func:`footprints` (one pass over
  the trace) give what ``trace.decode_trace``, ``report._label_sums``,
  ``report._unique_lines_per_group`` and ``report._footprints`` give; the
  float sums bit for bit, each term computed as NumPy computes it and added
  in the order ``np.bincount`` adds it.

``tests/test_cache_model.py`` and ``tests/test_reuse.py`` check every
compiled result against the NumPy engine's, array for array, on random and
real traces (and whole reports, dict for dict).  ``IBAO_CL_PROFILER_ENGINE=numpy`` (or setting :data:`ENGINE`)
forces the NumPy engine; the compiled functions are cached on disk by numba
after their first call (a few seconds of compilation, once).
"""

from __future__ import annotations

import importlib.util
import os
import threading

import numpy as np

#: Whether numba is installed (optional: the "bench" extra).  It is imported, and the loops compiled or loaded
#: from numba's cache, on the first compiled call, so that ``import ibao_cl`` does not pay for it.
AVAILABLE = importlib.util.find_spec("numba") is not None

ENV_ENGINE = "IBAO_CL_PROFILER_ENGINE"
#: "auto" (compiled where numba is installed) or "numpy"; read from $IBAO_CL_PROFILER_ENGINE at import.
ENGINE = os.environ.get(ENV_ENGINE, "auto").strip().lower() or "auto"
#: Set-associative caches of more ways than this replay in the NumPy engine (the compiled one scans a set's ways).
MAX_WAYS = 64


def enabled() -> bool:
    """Whether the compiled engine serves the profiler now (numba installed and not switched off)."""
    if ENGINE not in ("auto", "numpy"):
        raise ValueError(f"{ENV_ENGINE} / compiled.ENGINE must be 'auto' or 'numpy', got {ENGINE!r}")
    return AVAILABLE and ENGINE == "auto"


_LOOPS: list[tuple[str, object, bool]] = []  # (global name, Python function, inline) in dependency order
_LOADED = threading.Event()
_LOADING = threading.Lock()


def _register(name: str, function, inline: bool = False) -> None:
    _LOOPS.append((name, function, inline))


def _load() -> None:
    """Compile (or load from numba's cache) every loop of this module, once."""
    if _LOADED.is_set():
        return
    with _LOADING:
        if _LOADED.is_set():
            return
        import numba

        for name, function, inline in _LOOPS:
            options = {"inline": "always"} if inline else {}
            globals()[name] = numba.njit(cache=True, nogil=True, **options)(function)
        _LOADED.set()


# ---- one cache level -------------------------------------------------------------------------------------------


#: Slots past a set's ``ways`` (up to its width, :func:`_width`) are disabled: never matched, never filled.
DISABLED_TAG = -2
NEVER = np.iinfo(np.int64).max


def _width(ways):
    """Slots per set: ways rounded up to 4, 8, 16 or MAX_WAYS (a literal width that the compiler unrolls)."""
    return 4 if ways <= 4 else 8 if ways <= 8 else 16 if ways <= 16 else MAX_WAYS


def _new_sets(n_sets, ways, width):
    """Tags (-1: empty, -2: disabled), last-use times and valid sectors of ``n_sets`` sets of ``width`` slots."""
    tags = np.full(n_sets * width, -1, np.int64)
    stamps = np.full(n_sets * width, -1, np.int64)
    for s in range(n_sets):
        for w in range(ways, width):
            tags[s * width + w] = DISABLED_TAG
            stamps[s * width + w] = NEVER
    return tags, stamps, np.zeros(n_sets * width, np.uint64)


def _lookup(tags, stamps, valid, base, width, tag, want, sectored, now):
    """One access at time ``now`` to the set in slots [base, base + width): (hit, missed sectors).

    A hit refreshes its slot's last use; a miss fills the slot used longest ago (an empty one first: last use -1;
    disabled slots never: last use NEVER).  Lines are >= 0, so empty and disabled slots never match.
    """
    found = -1
    for w in range(width):
        found = w if tags[base + w] == tag else found
    if found >= 0:
        slot = base + found
        hit = True
        missed = (want & ~valid[slot]) if sectored else np.uint64(0)
        valid[slot] |= want
    else:
        victim = 0
        oldest = stamps[base]
        for w in range(1, width):
            last = stamps[base + w]
            older = last < oldest
            victim = w if older else victim
            oldest = last if older else oldest
        slot = base + victim
        hit = False
        missed = want
        tags[slot] = tag
        valid[slot] = want
    stamps[slot] = now
    return hit, missed


_register("_new_sets_jit", _new_sets)
_register("_lookup_jit", _lookup, inline=True)
_register("_width_jit", _width)


def _access(tags, stamps, valid, set_number, width, tag, want, sectored, now):
    """:func:`_lookup` on set ``set_number`` of sets of ``width`` slots, with the width a literal."""
    if width == 4:
        return _lookup_jit(tags, stamps, valid, set_number * 4, 4, tag, want, sectored, now)
    if width == 8:
        return _lookup_jit(tags, stamps, valid, set_number * 8, 8, tag, want, sectored, now)
    if width == 16:
        return _lookup_jit(tags, stamps, valid, set_number * 16, 16, tag, want, sectored, now)
    return _lookup_jit(tags, stamps, valid, set_number * MAX_WAYS, MAX_WAYS, tag, want, sectored, now)


_register("_access_jit", _access, inline=True)


def _lru_kernel(set_index, line, mask, ways, n_sets, sectored):
    n = line.size
    hit = np.empty(n, np.bool_)
    missed = np.empty(n, np.uint64)
    width = _width_jit(ways)
    tags, stamps, valid = _new_sets_jit(n_sets, ways, width)
    for i in range(n):
        hit[i], missed[i] = _access_jit(tags, stamps, valid, set_index[i], width, line[i], mask[i], sectored, i)
    return hit, missed


_register("_lru", _lru_kernel)


def lru_lines(set_index: np.ndarray, line: np.ndarray, sector_mask: np.ndarray, ways: int, sectored: bool):
    """``cache.simulate_lines``'s answer, compiled: (line_hit, missed_mask) in access order."""
    _load()
    set_index = np.ascontiguousarray(set_index, dtype=np.int64)
    n_sets = int(set_index.max()) + 1 if set_index.size else 1
    if n_sets > 4 * set_index.size + 1024:  # sparse set numbers: number the sets that occur
        _, set_index = np.unique(set_index, return_inverse=True)
        set_index = set_index.astype(np.int64).ravel()
        n_sets = int(set_index.max()) + 1
    return _lru(set_index, np.ascontiguousarray(line, dtype=np.int64),
                np.ascontiguousarray(sector_mask, dtype=np.uint64), int(ways), n_sets, bool(sectored))


def _popcount(x):
    count = 0
    while x:
        x &= x - np.uint64(1)
        count += 1
    return count


_register("_popcount_jit", _popcount)


def _hierarchy_kernel(acc_line, acc_mask, acc_cu, l1_of_cu, l1_ways, l1_sets, l1_sectored, l2_of_cu, l2_ways,
                      l2_sets, l2_sectored, cover, l1_units, l2_fill_bytes, l1_instances, l2_instances):
    n = acc_line.size
    l1_pow2, l2_pow2 = (l1_sets & (l1_sets - 1)) == 0, (l2_sets & (l2_sets - 1)) == 0
    width1, width2 = _width_jit(l1_ways), _width_jit(l2_ways)
    tags1, stamps1, valid1 = _new_sets_jit(l1_instances * l1_sets, l1_ways, width1)
    tags2, stamps2, valid2 = _new_sets_jit(l2_instances * l2_sets, l2_ways, width2)
    l1_instance = np.empty(n, np.int32)
    l1_hit = np.empty(n, np.bool_)
    l1_missed = np.empty(n, np.uint64)
    l2_requested = np.zeros(n, np.uint64)
    l2_hit = np.zeros(n, np.bool_)
    l2_missed = np.zeros(n, np.uint64)
    dram_bytes = np.zeros(n, np.int32)
    zero, one = np.uint64(0), np.uint64(1)
    sets1, sets2 = np.uint64(l1_sets), np.uint64(l2_sets)
    for i in range(n):
        tag = acc_line[i]
        cu = acc_cu[i]
        instance = l1_of_cu[cu]
        l1_instance[i] = instance
        in_set = (tag & (l1_sets - 1)) if l1_pow2 else np.int64(np.uint64(tag) % sets1)
        hit, missed = _access_jit(tags1, stamps1, valid1, instance * l1_sets + in_set, width1, tag, acc_mask[i],
                                  l1_sectored, i)
        l1_hit[i] = hit
        l1_missed[i] = missed
        if missed == zero:
            continue
        want2 = zero
        for bit in range(l1_units):
            if (missed >> np.uint64(bit)) & one:
                want2 |= cover[bit]
        l2_requested[i] = want2
        in_set = (tag & (l2_sets - 1)) if l2_pow2 else np.int64(np.uint64(tag) % sets2)
        hit, missed2 = _access_jit(tags2, stamps2, valid2, l2_of_cu[cu] * l2_sets + in_set, width2, tag, want2,
                                   l2_sectored, i)
        l2_hit[i] = hit
        l2_missed[i] = missed2
        dram_bytes[i] = _popcount_jit(missed2) * l2_fill_bytes
    return l1_instance, l1_hit, l1_missed, l2_requested, l2_hit, l2_missed, dram_bytes


_register("_hierarchy", _hierarchy_kernel)


def hierarchy(acc_line: np.ndarray, acc_mask: np.ndarray, acc_cu: np.ndarray, preset, cover: np.ndarray) -> dict:
    """``issue._simulate_hierarchy``'s dict in one compiled pass (L1, then L2 on each L1 miss, in order)."""
    _load()
    l1, l2 = preset.l1, preset.l2
    cus = np.arange(preset.compute_units, dtype=np.int64)
    out = _hierarchy(np.ascontiguousarray(acc_line, dtype=np.int64), np.ascontiguousarray(acc_mask, dtype=np.uint64),
                     np.ascontiguousarray(acc_cu, dtype=np.int64), cus // preset.l1_shared_by, l1.ways, l1.sets,
                     l1.sectors_per_line > 1, cus // preset.l2_group, l2.ways, l2.sets, l2.sectors_per_line > 1,
                     np.ascontiguousarray(cover, dtype=np.uint64), l1.sectors_per_line, l2.fill_bytes,
                     -(-preset.compute_units // preset.l1_shared_by), -(-preset.compute_units // preset.l2_group))
    names = ("l1_instance", "l1_hit", "l1_missed", "l2_requested", "l2_hit", "l2_missed", "dram_bytes")
    return dict(zip(names, out))


def _outcomes_kernel(u_bit, unit_access, l1_missed, l2_missed, cover, group, f1, f2):
    n = u_bit.size
    l1_hit = np.empty(n, np.bool_)
    l2_hit = np.empty(n, np.bool_)
    l2_bytes = np.empty(n, np.float64)
    dram = np.empty(n, np.float64)
    one, zero = np.uint64(1), np.uint64(0)
    for i in range(n):
        bit = u_bit[i]
        a = unit_access[i]
        missed = (l1_missed[a] >> np.uint64(bit)) & one
        x2 = l2_missed[a] & cover[bit]
        l1_hit[i] = missed == zero
        l2_hit[i] = missed != zero and x2 == zero
        l2_bytes[i] = float(f1) if missed != zero else 0.0
        if missed == zero:
            dram[i] = 0.0
        elif f1 >= f2:
            dram[i] = float(_popcount_jit(x2)) * f2
        elif x2 != zero:
            sharing = _popcount_jit(l1_missed[a] & group[bit])
            dram[i] = f2 / float(max(sharing, 1))
        else:
            dram[i] = 0.0
    return l1_hit, l2_hit, l2_bytes, dram


_register("_outcomes", _outcomes_kernel)


def unit_outcomes(u_bit, unit_access, l1_missed, l2_missed, cover: np.ndarray, group: np.ndarray, f1: int, f2: int):
    """``issue._unit_outcomes``'s four arrays, compiled."""
    _load()
    return _outcomes(u_bit, unit_access, l1_missed, l2_missed, np.ascontiguousarray(cover, dtype=np.uint64),
                     np.ascontiguousarray(group, dtype=np.uint64), int(f1), int(f2))


def _addresses_kernel(addr, line_shift, fill_shift, sets, ways, sectored):
    n = addr.size
    line_hit = np.empty(n, np.bool_)
    sector_hit = np.empty(n, np.bool_)
    width = _width_jit(ways)
    tags, stamps, valid = _new_sets_jit(sets, ways, width)
    pow2 = (sets & (sets - 1)) == 0
    line_mask = (np.int64(1) << line_shift) - 1
    modulus = np.uint64(sets)
    for i in range(n):
        a = addr[i]
        line = a >> line_shift
        want = np.uint64(1) << np.uint64((a & line_mask) >> fill_shift)
        in_set = (line & (sets - 1)) if pow2 else np.int64(np.uint64(line) % modulus)
        hit, missed = _access_jit(tags, stamps, valid, in_set, width, line, want, sectored, i)
        line_hit[i] = hit
        sector_hit[i] = hit and missed == 0
    return line_hit, sector_hit


_register("_addresses", _addresses_kernel)


def simulate_addresses(addr: np.ndarray, cache) -> tuple[np.ndarray, np.ndarray]:
    """``cache.simulate_detailed``'s (line_hit, sector_hit) for non-negative int64 byte addresses, compiled."""
    _load()
    return _addresses(np.ascontiguousarray(addr, dtype=np.int64), cache.line_bytes.bit_length() - 1,
                      cache.fill_bytes.bit_length() - 1, cache.sets, cache.ways, cache.sectors_per_line > 1)


def _summary_kernel(trace):
    n = trace.size
    lo = np.full(5, np.iinfo(np.int64).max, np.int64)  # item, fetch, x, y, buffer
    hi = np.full(5, np.iinfo(np.int64).min, np.int64)
    ordered = True
    previous = np.int64(-1)
    for i in range(n):
        row = trace[i]
        values = (np.int64(row.item), np.int64(row.fetch), np.int64(row.x), np.int64(row.y), np.int64(row.buffer))
        for k in range(5):
            lo[k] = min(lo[k], values[k])
            hi[k] = max(hi[k], values[k])
        pair = (values[0] << 32) | (values[1] & 0xFFFFFFFF)
        if pair <= previous and i > 0:
            ordered = False
        previous = pair
    return lo, hi, ordered


_register("_summary", _summary_kernel)


def trace_summary(trace: np.ndarray) -> tuple[dict, dict, bool]:
    """Minimum and maximum of each trace field, and whether rows are sorted by (item, fetch) without repeats."""
    _load()
    lo, hi, ordered = _summary(trace)
    names = ("item", "fetch", "x", "y", "buffer")
    return dict(zip(names, lo.tolist())), dict(zip(names, hi.tolist())), bool(ordered)


# ---- issue order ----------------------------------------------------------------------------------------------


def _keys_kernel(trace, item_key, unit_table, width, plane, fetch_shift, unit_shift):
    n = trace.size
    key = np.empty(n, np.int64)
    for i in range(n):
        row = trace[i]
        unit = np.int64(unit_table[np.int64(row.buffer) * plane + np.int64(row.y) * width + row.x])
        key[i] = item_key[row.item] | (np.int64(row.fetch) << fetch_shift) | (unit << unit_shift)
    return key


_register("_keys", _keys_kernel)


def _max_kernel(values):
    top = values[0]
    for v in values:
        top = max(top, v)
    return top


_register("_max_u8", _max_kernel)


def unit_table(amap, unit_bytes: int, buffers: int) -> np.ndarray:
    """L1 fill unit (address // unit_bytes) of every texel of the first ``buffers`` buffers, from the layout code."""
    width, height = amap.width, amap.height
    dtype = np.int32 if (amap.end >> (unit_bytes.bit_length() - 1)) < 2**31 else np.int64
    table = np.empty(buffers * width * height, dtype=dtype)
    ys, xs = np.divmod(np.arange(width * height, dtype=np.int64), width)
    shift = unit_bytes.bit_length() - 1
    for b in range(buffers):
        rows = slice(b * width * height, (b + 1) * width * height)
        table[rows] = amap.addresses(xs, ys, np.full(xs.size, b, dtype=np.int64), check=False) >> shift
    return table


def issue_keys(arr: np.ndarray, item_key: np.ndarray, amap, kf, unit_bytes: int) -> np.ndarray | None:
    """``issue._sort_keys``'s unsorted keys, or None where a texel table would cost more than it saves."""
    _load()
    buffers = int(_max_u8(arr["buffer"])) + 1  # only the buffers the trace reads need a table
    if arr.size < buffers * amap.width * amap.height:
        return None
    table = unit_table(amap, unit_bytes, buffers)
    return _keys(arr, item_key, table, np.int64(amap.width), np.int64(amap.width * amap.height),
                 np.int64(kf.shift["fetch"]), np.int64(kf.shift["unit"]))


def _coalesce_counts(key, unit_shift, sector_shift, line_bits):
    n = key.size
    units = accesses = requests = 0
    for i in range(n):
        k = key[i]
        if i == 0 or (k >> unit_shift) != (key[i - 1] >> unit_shift):
            units += 1
            a = k >> (unit_shift + sector_shift)
            if i == 0 or a != (key[i - 1] >> (unit_shift + sector_shift)):
                accesses += 1
                if i == 0 or (a >> line_bits) != (key[i - 1] >> (unit_shift + sector_shift + line_bits)):
                    requests += 1
    return units, accesses, requests


def _coalesce_kernel(key, unit_shift, sector_shift, line_bits, label_mask, units, accesses, requests):
    n = key.size
    groups = 0
    for i in range(n):
        if i == 0 or key[i] != key[i - 1]:
            groups += 1
    fg_unit = np.empty(groups, np.int32)
    fg_label = np.empty(groups, np.int64)
    fg_count = np.empty(groups, np.int32)
    unit_access = np.empty(units, np.int32)
    unit_lanes = np.empty(units, np.int32)
    unit_bit = np.empty(units, np.uint8)
    acc_line = np.empty(accesses, np.int64)
    acc_mask = np.empty(accesses, np.uint64)
    acc_request = np.empty(accesses, np.int32)
    req_key = np.empty(requests, np.int64)
    req_lanes = np.empty(requests, np.int32)
    req_lines = np.empty(requests, np.int32)
    req_units = np.empty(requests, np.int32)
    g = u = a = r = -1
    access_shift = unit_shift + sector_shift
    request_shift = access_shift + line_bits
    sector_mask = (np.int64(1) << sector_shift) - 1
    line_mask = (np.int64(1) << line_bits) - 1
    one = np.uint64(1)
    for i in range(n):
        k = key[i]
        first = i == 0
        if first or k != key[i - 1]:
            if first or (k >> unit_shift) != (key[i - 1] >> unit_shift):
                if first or (k >> access_shift) != (key[i - 1] >> access_shift):
                    if first or (k >> request_shift) != (key[i - 1] >> request_shift):
                        r += 1
                        req_key[r] = k >> request_shift
                        req_lanes[r] = 0
                        req_lines[r] = 0
                        req_units[r] = 0
                    a += 1
                    acc_line[a] = (k >> access_shift) & line_mask
                    acc_mask[a] = 0
                    acc_request[a] = r
                    req_lines[r] += 1
                u += 1
                bit = (k >> unit_shift) & sector_mask
                unit_bit[u] = bit
                unit_access[u] = a
                unit_lanes[u] = 0
                acc_mask[a] |= one << np.uint64(bit)
                req_units[r] += 1
            g += 1
            fg_unit[g] = u
            fg_label[g] = k & label_mask
            fg_count[g] = 0
        fg_count[g] += 1
        unit_lanes[u] += 1
        req_lanes[r] += 1
    return (fg_unit, fg_label, fg_count, unit_access, unit_lanes, unit_bit, acc_line, acc_mask, acc_request,
            req_key, req_lanes, req_lines, req_units)


_register("_counts", _coalesce_counts)
_register("_coalesce_jit", _coalesce_kernel)


def coalesce(key: np.ndarray, kf, sector_shift: int) -> dict[str, np.ndarray]:
    """``issue._coalesce``'s arrays (same dtypes), from one pass over the sorted keys."""
    _load()
    unit_shift = kf.shift["unit"]
    line_bits = kf.bits["unit"] - sector_shift
    units, accesses, requests = _counts(key, unit_shift, sector_shift, line_bits)
    (fg_unit, fg_label, fg_count, unit_access, unit_lanes, unit_bit, acc_line, acc_mask, acc_request, req_key,
     req_lanes, req_lines, req_units) = _coalesce_jit(key, unit_shift, sector_shift, line_bits,
                                                      (1 << kf.bits["label"]) - 1, units, accesses, requests)
    base = kf.shift["cu"]

    def field(name):
        return (req_key >> (kf.shift[name] - base)) & ((1 << kf.bits[name]) - 1)

    return {
        "fg_unit": fg_unit, "fg_label": fg_label.astype(np.uint8 if kf.bits["label"] <= 8 else np.int32),
        "fg_count": fg_count, "unit_access": unit_access, "unit_lanes": unit_lanes, "unit_bit": unit_bit,
        "acc_line": acc_line, "acc_mask": acc_mask, "acc_request": acc_request,
        "req_cu": field("cu"), "req_slot": field("slot"), "req_batch": field("batch"),
        "req_lanes": req_lanes, "req_lines": req_lines, "req_units": req_units,
    }


# ---- reuse distances --------------------------------------------------------------------------------------------


def _fenwick_kernel(prev):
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


_register("_fenwick", _fenwick_kernel)


def distances_from_previous(prev: np.ndarray) -> np.ndarray:
    """Exact stack distances of a sequence given each access's previous access to its line (-1: none)."""
    _load()
    return _fenwick(np.ascontiguousarray(prev, dtype=np.int64))


def _counting_order(key, n_keys):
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


_register("_counting_order_jit", _counting_order)


def _stack_kernel(stream, line, n_streams, width):
    """Distances within each stream: a stable counting sort by stream, previous accesses from a table, Fenwick."""
    n = line.size
    order = _counting_order_jit(stream, n_streams)[0]
    last = np.full(n_streams * width, -1, np.int64)
    prev = np.empty(n, np.int64)
    for at in range(n):
        i = order[at]
        key = stream[i] * width + line[i]
        prev[at] = last[key]
        last[key] = at
    dist = _fenwick(prev)
    out = np.empty(n, np.int64)
    for at in range(n):
        out[order[at]] = dist[at]
    return out


_register("_stack", _stack_kernel)


def stack_distances(stream: np.ndarray | None, line: np.ndarray) -> np.ndarray | None:
    """``reuse.stack_distances`` without a cap, compiled; None where the (stream, line) table would be too sparse."""
    _load()
    n = line.size
    width = int(line.max()) + 1
    if stream is None:
        stream = np.zeros(n, dtype=np.int64)
        n_streams = 1
    else:
        n_streams = int(stream.max()) + 1
    if n_streams > 4 * n + 1024 or n_streams * width > 8 * n + (1 << 22):
        return None
    return _stack(np.ascontiguousarray(stream, dtype=np.int64), np.ascontiguousarray(line, dtype=np.int64),
                  n_streams, width)


# ---- trace decoding and report sums ------------------------------------------------------------------------------


def _count_used_kernel(slots, unused):
    used = 0
    for word in slots:
        used += word != unused
    return used


def _decode_kernel(slots, stride, unused, out):
    k = 0
    for i in range(slots.size):
        word = slots[i]
        if word != unused:
            row = out[k]
            row.item = i // stride
            row.fetch = i % stride
            row.x = word & 0x7FFF
            row.y = (word >> 15) & 0x1FFF
            row.buffer = word >> 28
            k += 1


_register("_count_used", _count_used_kernel)
_register("_decode", _decode_kernel)


def decode_trace(slots: np.ndarray, stride: int, unused, dtype: np.dtype) -> np.ndarray:
    """``trace.decode_trace``'s rows (structured ``dtype``) in two passes: count the used slots, then fill them."""
    _load()
    slots = np.ascontiguousarray(slots.reshape(-1, stride), dtype=np.uint32).ravel()  # refused as NumPy refuses it
    unused = np.uint32(unused)
    out = np.empty(_count_used(slots, unused), dtype=dtype)
    _decode(slots, np.int64(stride), unused, out)
    return out


def _label_sums_kernel(fg_label, fg_count, fg_unit, unit_access, unit_lanes, unit_l1_hit, unit_l2_hit, unit_l2_bytes,
                       unit_dram_bytes, acc_request, req_lanes, req_lines, req_units, req_group, group_lines, n_labels):
    """The ten sums of ``report._label_sums``, in rows; each term as NumPy computes it, added in the same order."""
    group_lanes = np.zeros(group_lines.size, np.int64)  # = the fetches of each work-group
    for r in range(req_lanes.size):
        group_lanes[req_group[r]] += req_lanes[r]
    sums = np.zeros((10, n_labels), np.float64)
    for i in range(fg_label.size):
        label = np.int64(fg_label[i])
        count = np.float64(fg_count[i])
        u = fg_unit[i]
        sums[0, label] += count
        sums[1, label] += count if unit_l1_hit[u] else 0.0
        sums[2, label] += count if unit_l2_hit[u] else 0.0
        share = count / unit_lanes[u]
        sums[3, label] += share * unit_l2_bytes[u]
        sums[4, label] += share * unit_dram_bytes[u]
        r = acc_request[unit_access[u]]
        req_share = count / req_lanes[r]
        sums[5, label] += req_share
        sums[6, label] += req_share * req_lines[r]
        sums[7, label] += req_share * req_units[r]
        g = req_group[r]
        group_share = count / np.float64(group_lanes[g])
        sums[8, label] += group_share
        sums[9, label] += group_share * group_lines[g]
    return sums


_register("_label_sums", _label_sums_kernel)

#: The rows of :func:`label_sums`, in order.
LABEL_SUMS = ("fetches", "l1_hit_fetches", "l2_hit_fetches", "l2_bytes", "dram_bytes", "requests", "request_lines",
              "request_sectors", "groups", "group_lines")


def label_sums(rp, n_labels: int, group_lines: np.ndarray) -> dict[str, np.ndarray]:
    """``report._label_sums``'s dict from one pass over the requests and one over the fetch groups of a Replay."""
    _load()
    sums = _label_sums(rp.fg_label, rp.fg_count, rp.fg_unit, rp.unit_access, rp.unit_lanes, rp.unit_l1_hit,
                       rp.unit_l2_hit, rp.unit_l2_bytes, rp.unit_dram_bytes, rp.acc_request, rp.req_lanes,
                       rp.req_lines, rp.req_units, rp.req_group, np.ascontiguousarray(group_lines, dtype=np.float64),
                       int(n_labels))
    return dict(zip(LABEL_SUMS, sums))


def _group_lines_kernel(req_group, req_lines, acc_line, n_groups, width):
    n = req_group.size
    first = np.zeros(n + 1, np.int64)  # request r's L1 accesses are [first[r], first[r + 1])
    for r in range(n):
        first[r + 1] = first[r] + req_lines[r]
    order, end = _counting_order_jit(req_group, n_groups)  # requests by work-group
    seen = np.full(width, -1, np.int32)  # the last work-group that counted each line
    lines = np.zeros(n_groups, np.float64)
    at = 0
    for g in range(n_groups):
        count = 0
        while at < end[g]:
            r = order[at]
            for a in range(first[r], first[r + 1]):
                line = acc_line[a]
                if seen[line] != g:
                    seen[line] = g
                    count += 1
            at += 1
        lines[g] = count
    return lines


_register("_group_lines", _group_lines_kernel)


def unique_lines_per_group(req_group: np.ndarray, req_lines: np.ndarray, acc_line: np.ndarray,
                           n_groups: int) -> np.ndarray | None:
    """``report._unique_lines_per_group``, compiled; None where a table of every line would be too sparse."""
    _load()
    width = int(acc_line.max()) + 1 if acc_line.size else 1
    if width > 8 * acc_line.size + (1 << 22) or n_groups >= 2**31:
        return None
    return _group_lines(req_group, req_lines, acc_line, int(n_groups), width)


def _footprints_kernel(trace, labels, n_labels, levels, first_mip):
    area = np.zeros(n_labels, np.float64)
    items = np.zeros(n_labels, np.int64)
    x0, x1 = np.zeros(levels, np.int64), np.zeros(levels, np.int64)
    y0, y1 = np.zeros(levels, np.int64), np.zeros(levels, np.int64)
    seen = np.zeros(levels, np.bool_)
    n = trace.size
    i = 0
    while i < n:
        item = trace[i].item
        seen[:] = False
        while i < n and trace[i].item == item:
            b = np.int64(trace[i].buffer)
            level = b - first_mip + 1 if b >= first_mip else 0
            x, y = np.int64(trace[i].x), np.int64(trace[i].y)
            if seen[level]:
                x0[level], x1[level] = min(x0[level], x), max(x1[level], x)
                y0[level], y1[level] = min(y0[level], y), max(y1[level], y)
            else:
                seen[level] = True
                x0[level] = x1[level] = x
                y0[level] = y1[level] = y
            i += 1
        label = labels[item]
        for level in range(levels):  # ascending, as report._footprints adds them
            if seen[level]:
                area[label] += np.float64((x1[level] - x0[level] + 1) * (y1[level] - y0[level] + 1))
        items[label] += 1
    return area, items


_register("_footprints", _footprints_kernel)


def footprints(trace: np.ndarray, labels: np.ndarray, n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """``report._footprints``'s (area, items) in one pass over the trace's runs of equal items."""
    from .layout import BUFFER_NAMES, FIRST_MIP_BUFFER

    _load()
    return _footprints(trace, np.ascontiguousarray(labels, dtype=np.int64), int(n_labels), len(BUFFER_NAMES),
                       FIRST_MIP_BUFFER)
