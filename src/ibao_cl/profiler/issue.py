"""GPU-like issue order: from a fetch trace to the access streams of L1 and L2.

The order assumed (every report carries :func:`issue_order`'s text):

1. Work-group ``g`` (linear id ``wgy * groups_x + wgx``) runs on compute unit
   ``g mod CUs``.  A CU holds ``resident_groups`` groups at once: its k-th
   group is in *batch* ``k div R`` at *slot* ``k mod R``; a batch's groups
   start together and the next batch starts when it is done (with equal work
   per group this is what "first free CU" dispatch does too).
2. Wavefronts are runs of ``wavefront`` consecutive linear local ids
   (``(gy mod ly) * lx + gx mod lx``).  A *request* is one fetch index of one
   wavefront, across its lanes that have that fetch; the traced kernels write
   each fetch at the slot of its instruction (kernels/common.h), so a fetch
   index is one fetch instruction.
3. Time steps: ``(batch, fetch index, slot, wavefront)`` for
   ``wave_order="interleaved"`` (every resident wavefront issues its k-th
   request before any issues its (k+1)-th), or ``(batch, slot, wavefront,
   fetch index)`` for ``"sequential"`` (a CPU SIMD vector runs all its
   fetches before the next).  All CUs advance together; within a step CU 0
   issues first, then CU 1, ...
4. Coalescing: a request's unique L1 fill units (sectors; lines if the L1 is
   unsectored) are grouped by line; each line is one L1 access (one tag
   lookup with a sector mask), lines in ascending address order.
5. An L1 instance serves ``l1_shared_by`` consecutive CUs; the L2 sees the
   L1 misses (the missed sectors, mapped to L2 fill units) in that same
   global order, i.e. round-robin over CUs by time step.
6. DRAM bytes = missed L2 fill units (sectors, or lines if unsectored) x
   their size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _jit
from ._jit import jit
from .cache import MAX_WAYS, _access, _new_sets, _width, simulate_lines
from .layout import BUFFER_NAMES, DEFAULT_TEXEL_BYTES, AddressMap
from .presets import Preset
from .presets import preset as lookup_preset
from .reuse import INT_BITS

TRACE_FIELDS = ("item", "fetch", "x", "y", "buffer")


@dataclass(frozen=True)
class Geometry:
    """Image, NDRange and work-group sizes of a traced launch (all in work-items / texels)."""

    width: int
    height: int
    local_x: int
    local_y: int
    global_x: int
    global_y: int

    @property
    def groups_x(self) -> int:
        return self.global_x // self.local_x

    @property
    def groups_y(self) -> int:
        return self.global_y // self.local_y

    @property
    def groups(self) -> int:
        return self.groups_x * self.groups_y

    @property
    def items(self) -> int:
        return self.global_x * self.global_y

    @property
    def group_size(self) -> int:
        return self.local_x * self.local_y

    def waves_per_group(self, wavefront: int) -> int:
        return -(-self.group_size // wavefront)


def make_geometry(width: int, height: int, local_size, global_size=None) -> Geometry:
    """Validate and complete the launch geometry (global size defaults to the image rounded up)."""
    try:
        lx, ly = (int(v) for v in local_size)
    except (TypeError, ValueError):
        raise TypeError(f"local_size must be a pair of positive integers (lx, ly), got {local_size!r}") from None
    if lx < 1 or ly < 1:
        raise ValueError(f"local_size must be positive, got {local_size!r}")
    if global_size is None:
        gx, gy = -(-width // lx) * lx, -(-height // ly) * ly
    else:
        try:
            gx, gy = (int(v) for v in global_size)
        except (TypeError, ValueError):
            raise TypeError(f"global_size must be a pair of integers (gx, gy), got {global_size!r}") from None
        if gx < width or gy < height or gx % lx or gy % ly:
            raise ValueError(
                f"global_size {global_size!r} must cover the image ({width}, {height}) and be a multiple of "
                f"local_size ({lx}, {ly})"
            )
    return Geometry(width, height, lx, ly, gx, gy)


def issue_order(preset: Preset, geometry: Geometry) -> str:
    """The issue order assumed, in words, with this preset's and launch's numbers."""
    if preset.wave_order == "interleaved":
        steps = ("Time steps (batch, fetch index, slot, wavefront): every resident wavefront issues its k-th "
                 "request before any issues its (k+1)-th")
    else:
        steps = ("Time steps (batch, slot, wavefront, fetch index): each wavefront issues all its requests "
                 "before the next wavefront starts")
    l2 = "one L2 shared by all CUs" if preset.l2_group >= preset.compute_units else f"an L2 per {preset.l2_group} CU(s)"
    unit = "sector" if preset.l1.sector_bytes else "line"
    dram_unit = "sectors" if preset.l2.sector_bytes else "lines"
    coalescing = ("A request's unique L1 sectors, grouped by line, reach its L1 as one access (a tag lookup with a "
                  "sector mask) per line" if preset.l1.sector_bytes else
                  "A request's unique L1 lines reach its L1 as one access each")
    return (
        f"Work-group g (linear id wgy*{geometry.groups_x}+wgx, {geometry.groups} groups of "
        f"{geometry.local_x}x{geometry.local_y}) runs on compute unit g mod {preset.compute_units}; each CU holds "
        f"{preset.resident_groups} resident group(s): its k-th group is in batch k div {preset.resident_groups}, "
        f"slot k mod {preset.resident_groups}, and a batch's groups start and finish together. Wavefronts are "
        f"{preset.wavefront} consecutive linear local ids ((gy mod {geometry.local_y})*{geometry.local_x} + gx mod "
        f"{geometry.local_x}). A request is one fetch index of one wavefront across its lanes that have it. "
        f"{steps}; all CUs advance together, CU 0 issuing first in each step. {coalescing}, in ascending address "
        f"order. An L1 serves "
        f"{preset.l1_shared_by} CU(s); {l2}, seeing the L1 misses (missed {unit}s) in the same global order "
        f"(round-robin over CUs by time step). DRAM bytes = missed L2 {dram_unit} x {preset.dram_fill_bytes} B."
    )


@dataclass(frozen=True)
class Replay:
    """A trace replayed through one preset, at four granularities (arrays in issue order).

    Attributes
    ----------
    fg_unit, fg_label, fg_count
        Fetch groups, one per (request, L1 fill unit, label): the unit (row of
        ``unit_*``), the work-items' label, the number of fetches.
    unit_access, unit_lanes, unit_l1_hit, unit_l2_hit, unit_l2_bytes, unit_dram_bytes
        One per (request, L1 fill unit): its L1 access (row of ``acc_*``), the
        fetches (lanes) asking for it, whether L1 had it, whether L2 supplied
        it (False where L1 hit), bytes it moved from L2, DRAM bytes attributed
        to it (float; an L2 unit shared by several missed units is split).
    acc_request, acc_line, acc_l1_instance, acc_l1_line_hit, acc_l1_requested, acc_l1_missed
        One per L1 access (request, line): request (row of ``req_*``), line
        number (byte address // line size), L1 instance, tag hit, requested
        and missed L1 fill-unit masks (bit s = unit s of the line).
    acc_l2_requested, acc_l2_line_hit, acc_l2_missed, acc_dram_bytes
        The L2 access an L1 miss makes (masks 0 and hit False where L1 had
        everything): requested and missed L2 fill-unit masks, DRAM bytes.
    req_cu, req_group, req_lanes, req_lines, req_units
        One per request: compute unit, linear work-group id, fetches, unique
        lines, unique L1 fill units.
    address_map : AddressMap
        Where each buffer lies.
    """

    fg_unit: np.ndarray
    fg_label: np.ndarray
    fg_count: np.ndarray
    unit_access: np.ndarray
    unit_lanes: np.ndarray
    unit_l1_hit: np.ndarray
    unit_l2_hit: np.ndarray
    unit_l2_bytes: np.ndarray
    unit_dram_bytes: np.ndarray
    acc_request: np.ndarray
    acc_line: np.ndarray
    acc_l1_instance: np.ndarray
    acc_l1_line_hit: np.ndarray
    acc_l1_requested: np.ndarray
    acc_l1_missed: np.ndarray
    acc_l2_requested: np.ndarray
    acc_l2_line_hit: np.ndarray
    acc_l2_missed: np.ndarray
    acc_dram_bytes: np.ndarray
    req_cu: np.ndarray
    req_group: np.ndarray
    req_lanes: np.ndarray
    req_lines: np.ndarray
    req_units: np.ndarray
    address_map: AddressMap


def check_trace(trace, geometry: Geometry) -> np.ndarray:
    """Validate a trace (fields, ranges, order); returns it as a structured ndarray."""
    arr = np.asarray(trace)
    names = arr.dtype.names or ()
    missing = [f for f in TRACE_FIELDS if f not in names]
    if arr.ndim != 1 or missing:
        raise ValueError(f"trace must be a 1-D structured array with fields {TRACE_FIELDS}; missing {missing}, "
                         f"shape {arr.shape}")
    if arr.size == 0:
        return arr
    summary = None
    if _jit.enabled() and integer_fields(arr):  # one compiled pass for all
        summary = _trace_summary(arr)
        low, high = summary[0], summary[1]
    else:
        low = {name: int(arr[name].min()) for name in TRACE_FIELDS}
        high = {name: int(arr[name].max()) for name in TRACE_FIELDS}
    for name, hi in (("item", geometry.items), ("x", geometry.width), ("y", geometry.height)):
        lo_v, hi_v = low[name], high[name]
        if lo_v < 0 or hi_v >= hi:
            raise ValueError(f"trace field {name!r} must lie in [0, {hi}), got range [{lo_v}, {hi_v}]")
    if low["fetch"] < 0:
        raise ValueError(f"trace field 'fetch' must be >= 0, got minimum {low['fetch']}")
    if low["buffer"] < 0 or high["buffer"] >= len(BUFFER_NAMES):
        raise ValueError(f"trace field 'buffer' must be 0 (depth), 1 (normals), 2 (AO) or 3..{len(BUFFER_NAMES) - 1} "
                         f"(IBAO's mip levels), got range [{low['buffer']}, {high['buffer']}]")
    if summary is not None:
        if not summary[2]:
            raise ValueError("trace rows must be sorted by (item, fetch) with one row per fetch")
        return arr
    chunk = 1 << 20
    for lo in range(0, arr.size - 1, chunk):
        part = arr[lo:lo + chunk + 1]
        pair = (part["item"].astype(np.int64) << 32) | part["fetch"]
        if (pair[1:] <= pair[:-1]).any():
            raise ValueError("trace rows must be sorted by (item, fetch) with one row per fetch")
    return arr


def integer_fields(arr: np.ndarray) -> bool:
    """Whether every field of a trace is an integer (what the compiled passes over its rows take)."""
    return all(arr.dtype[f].kind in "iu" for f in TRACE_FIELDS)


@jit
def _summary_loop(trace):
    """Minimum and maximum of item, fetch, x, y, buffer, and whether (item, fetch) increases strictly."""
    n = trace.size
    lo = np.full(5, np.iinfo(np.int64).max, np.int64)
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


def _trace_summary(arr: np.ndarray) -> tuple[dict, dict, bool]:
    """:func:`check_trace`'s minima, maxima (by field) and order, from one compiled pass."""
    lo, hi, ordered = _summary_loop(arr)
    return dict(zip(TRACE_FIELDS, lo.tolist())), dict(zip(TRACE_FIELDS, hi.tolist())), bool(ordered)


@dataclass(frozen=True)
class _KeyFields:
    """Bit fields of the int64 sort key, least significant first."""

    shift: dict[str, int]
    bits: dict[str, int]

    def get(self, key: np.ndarray, name: str) -> np.ndarray:
        return (key >> self.shift[name]) & ((1 << self.bits[name]) - 1)


def _key_fields(names: list[str], sizes: dict[str, int]) -> _KeyFields:
    shift, bits, at = {}, {}, 0
    for name in names:
        shift[name], bits[name] = at, max(int(sizes[name]) - 1, 0).bit_length()
        at += bits[name]
    if at > INT_BITS:
        raise ValueError(f"the issue-order sort key needs {at} bits (> {INT_BITS}): trace or image too large")
    return _KeyFields(shift, bits)


def _new_runs(keys: np.ndarray) -> np.ndarray:
    """True where a run of equal consecutive keys starts."""
    new = np.ones(keys.size, dtype=bool)
    new[1:] = keys[1:] != keys[:-1]
    return new


def _item_keys(geo: Geometry, preset: Preset, labels: np.ndarray, kf: _KeyFields) -> np.ndarray:
    """The per-work-item part of the key: label, CU, wavefront, slot, batch."""
    ids = np.arange(geo.items, dtype=np.int64)
    gx, gy = ids % geo.global_x, ids // geo.global_x
    group = (gy // geo.local_y) * geo.groups_x + gx // geo.local_x
    lid = (gy % geo.local_y) * geo.local_x + gx % geo.local_x
    k_on_cu = group // preset.compute_units
    res = preset.resident_groups
    return ((labels << kf.shift["label"]) | ((group % preset.compute_units) << kf.shift["cu"])
            | ((lid // preset.wavefront) << kf.shift["wave"]) | ((k_on_cu % res) << kf.shift["slot"])
            | ((k_on_cu // res) << kf.shift["batch"]))


def _sort_keys(arr: np.ndarray, item_key: np.ndarray, amap: AddressMap, kf: _KeyFields, unit_bytes: int,
               chunk: int = 1 << 20) -> np.ndarray:
    """The sorted int64 issue-order key of every fetch (built in chunks to bound temporaries)."""
    key = np.empty(arr.size, dtype=np.int64)
    unit_shift = unit_bytes.bit_length() - 1
    for lo in range(0, arr.size, chunk):
        part = arr[lo:lo + chunk]
        out = key[lo:lo + chunk]
        np.take(item_key, part["item"], out=out)
        out |= part["fetch"].astype(np.int64) << kf.shift["fetch"]
        out |= (amap.addresses(part["x"], part["y"], part["buffer"], check=False) >> unit_shift) << kf.shift["unit"]
    key.sort()
    return key


@jit
def _keys_loop(trace, item_key, table, width, plane, fetch_shift, unit_shift):
    """:func:`_sort_keys`'s keys, unsorted, with each texel's fill unit from ``table`` (:func:`_unit_table`)."""
    n = trace.size
    key = np.empty(n, np.int64)
    for i in range(n):
        row = trace[i]
        unit = np.int64(table[np.int64(row.buffer) * plane + np.int64(row.y) * width + row.x])
        key[i] = item_key[row.item] | (np.int64(row.fetch) << fetch_shift) | (unit << unit_shift)
    return key


def _unit_table(amap: AddressMap, unit_bytes: int, buffers: int) -> np.ndarray:
    """L1 fill unit (address // unit_bytes) of every texel of the first ``buffers`` buffers, from the layout code."""
    width, height = amap.width, amap.height
    shift = unit_bytes.bit_length() - 1
    table = np.empty(buffers * width * height, dtype=np.int32 if (amap.end >> shift) < 2**31 else np.int64)
    ys, xs = np.divmod(np.arange(width * height, dtype=np.int64), width)
    for b in range(buffers):
        rows = slice(b * width * height, (b + 1) * width * height)
        table[rows] = amap.addresses(xs, ys, np.full(xs.size, b, dtype=np.int64), check=False) >> shift
    return table


def _sort_keys_compiled(arr: np.ndarray, item_key: np.ndarray, amap: AddressMap, kf: _KeyFields, unit_bytes: int,
                        buffers: int) -> np.ndarray | None:
    """:func:`_sort_keys` from one compiled pass, or None where a texel table would cost more than it saves.

    Only the ``buffers`` buffers that the trace reads need a table.
    """
    if arr.size < buffers * amap.width * amap.height:
        return None
    table = _unit_table(amap, unit_bytes, buffers)
    key = _keys_loop(arr, item_key, table, np.int64(amap.width), np.int64(amap.width * amap.height),
                     np.int64(kf.shift["fetch"]), np.int64(kf.shift["unit"]))
    key.sort()
    return key


def replay(trace, *, width: int, height: int, local_size, preset: Preset | str, global_size=None,
           item_labels: np.ndarray | None = None, n_labels: int = 1,
           texel_bytes: tuple[int, ...] = DEFAULT_TEXEL_BYTES) -> Replay:
    """Replay a fetch trace through ``preset``'s issue order and caches.

    Parameters
    ----------
    trace : structured ndarray
        Fields item, fetch, x, y, buffer; rows sorted by (item, fetch).
    width, height : int
        Image size in texels.
    local_size : (int, int)
        Work-group size (lx, ly) in work-items.
    preset : Preset or str
        Issue parameters, caches and texture layout (or a preset name).
    global_size : (int, int), optional
        NDRange size; default the image rounded up to the local size.
    item_labels : int ndarray, optional
        A label in ``[0, n_labels)`` per work-item (e.g. its depth bin); the
        replay keeps fetch counts per label so that reports can split them.
    n_labels : int
        Number of labels.
    texel_bytes : tuple of int
        Bytes per texel of buffers 0, 1, 2 (depth, normals, AO); a method
        whose depth texel carries more (IBAO's 8-byte surfels) says so here.

    Returns
    -------
    Replay
    """
    geo = make_geometry(width, height, local_size, global_size)
    arr = check_trace(trace, geo)
    labels = np.zeros(geo.items, dtype=np.int64) if item_labels is None else np.asarray(item_labels, dtype=np.int64)
    if labels.shape != (geo.items,):
        raise ValueError(f"item_labels must have one entry per work-item ({geo.items}), got shape {labels.shape}")
    if labels.size and (labels.min() < 0 or labels.max() >= n_labels):
        raise ValueError(f"item_labels must lie in [0, {n_labels}), got range [{labels.min()}, {labels.max()}]")
    return replay_checked(arr, geo, lookup_preset(preset), labels, n_labels, texel_bytes)


def replay_checked(arr: np.ndarray, geo: Geometry, preset: Preset, labels: np.ndarray, n_labels: int,
                   texel_bytes: tuple[int, ...] = DEFAULT_TEXEL_BYTES) -> Replay:
    """:func:`replay` on arguments already validated (a trace from :func:`check_trace`)."""
    amap = AddressMap(geo.width, geo.height, preset.layout, tuple(texel_bytes))
    buffers = int(arr["buffer"].max()) + 1 if arr.size else 0
    if buffers > len(amap.texel_bytes):
        raise ValueError(f"the trace reads buffer {buffers - 1} but texel_bytes names {len(amap.texel_bytes)} buffers")
    l1 = preset.l1
    sizes = {"label": n_labels, "unit": max(-(-amap.end // l1.fill_bytes), l1.sectors_per_line),
             "cu": preset.compute_units, "wave": geo.waves_per_group(preset.wavefront), "slot": preset.resident_groups,
             "fetch": int(arr["fetch"].max()) + 1 if arr.size else 1,
             "batch": -(-geo.groups // (preset.compute_units * preset.resident_groups))}
    if preset.wave_order == "interleaved":  # least significant first
        time_fields = ["wave", "slot", "fetch", "batch"]
    else:
        time_fields = ["fetch", "wave", "slot", "batch"]
    kf = _key_fields(["label", "unit", "cu", *time_fields], sizes)
    item_key = _item_keys(geo, preset, labels, kf)
    sector_shift = l1.sectors_per_line.bit_length() - 1
    fast = _jit.enabled() and arr.size > 0  # the same arrays from compiled passes (the *_loop functions)
    key = _sort_keys_compiled(arr, item_key, amap, kf, l1.fill_bytes, buffers) if fast else None
    if key is None:
        key = _sort_keys(arr, item_key, amap, kf, l1.fill_bytes)
    t = _coalesce_compiled(key, kf, sector_shift) if fast else _coalesce(key, kf, sector_shift)
    del key
    req_group = t["req_cu"] + preset.compute_units * (t["req_batch"] * preset.resident_groups + t["req_slot"])
    fast &= max(l1.ways, preset.l2.ways) <= MAX_WAYS
    if fast:
        simulate, outcomes = _simulate_hierarchy_compiled, _unit_outcomes_compiled
    else:
        simulate, outcomes = _simulate_hierarchy, _unit_outcomes
    sim = simulate(t["acc_line"], t["acc_mask"], t["req_cu"][t["acc_request"]], preset)
    unit_l1_hit, unit_l2_hit, unit_l2_bytes, unit_dram = outcomes(
        t["unit_bit"], t["unit_access"], sim["l1_missed"], sim["l2_missed"], preset)
    return Replay(
        fg_unit=t["fg_unit"], fg_label=t["fg_label"], fg_count=t["fg_count"],
        unit_access=t["unit_access"], unit_lanes=t["unit_lanes"], unit_l1_hit=unit_l1_hit, unit_l2_hit=unit_l2_hit,
        unit_l2_bytes=unit_l2_bytes, unit_dram_bytes=unit_dram,
        acc_request=t["acc_request"], acc_line=t["acc_line"], acc_l1_instance=sim["l1_instance"],
        acc_l1_line_hit=sim["l1_hit"], acc_l1_requested=_narrow(t["acc_mask"], l1.sectors_per_line),
        acc_l1_missed=_narrow(sim["l1_missed"], l1.sectors_per_line),
        acc_l2_requested=_narrow(sim["l2_requested"], preset.l2.sectors_per_line), acc_l2_line_hit=sim["l2_hit"],
        acc_l2_missed=_narrow(sim["l2_missed"], preset.l2.sectors_per_line),
        acc_dram_bytes=sim["dram_bytes"],
        req_cu=t["req_cu"], req_group=req_group, req_lanes=t["req_lanes"], req_lines=t["req_lines"],
        req_units=t["req_units"], address_map=amap,
    )


def _narrow(mask: np.ndarray, bits: int) -> np.ndarray:
    """A sector mask in the smallest unsigned dtype holding ``bits`` bits."""
    for dtype in (np.uint8, np.uint16, np.uint32):
        if bits <= 8 * np.dtype(dtype).itemsize:
            return mask.astype(dtype)
    return mask


def _coalesce(key: np.ndarray, kf: _KeyFields, sector_shift: int) -> dict[str, np.ndarray]:
    """Sorted fetch keys -> fetch groups -> units -> L1 accesses -> requests.

    Each level's rows are runs of equal keys once the finer fields are shifted
    out: label, then the sector within the line, then the line.
    """
    new = _new_runs(key)
    fg_start = np.flatnonzero(new)
    del new
    fg_key = key[fg_start]
    fg_count = np.diff(np.append(fg_start, key.size)).astype(np.int32)
    del fg_start
    fg_label = kf.get(fg_key, "label").astype(np.uint8 if kf.bits["label"] <= 8 else np.int32)
    ukey = fg_key >> kf.shift["unit"]  # request | unit
    del fg_key
    new = _new_runs(ukey)
    fg_unit = (np.cumsum(new, dtype=np.int32) - 1)
    u_start = np.flatnonzero(new)
    del new
    ukey = ukey[u_start]
    unit_lanes = np.add.reduceat(fg_count, u_start) if u_start.size else np.zeros(0, np.int32)
    del u_start
    unit_bit = (ukey & ((1 << sector_shift) - 1)).astype(np.uint8)
    akey = ukey >> sector_shift  # request | line
    del ukey
    new = _new_runs(akey)
    unit_access = np.cumsum(new, dtype=np.int32) - 1
    a_start = np.flatnonzero(new)
    del new
    acc_mask = (np.bitwise_or.reduceat(np.left_shift(np.uint64(1), unit_bit.astype(np.uint64)), a_start) if a_start.size
                else np.zeros(0, np.uint64))
    akey = akey[a_start]
    line_bits = kf.bits["unit"] - sector_shift
    acc_line = akey & ((1 << line_bits) - 1)
    rkey = akey >> line_bits  # request fields, cu lowest
    del akey
    new = _new_runs(rkey)
    acc_request = np.cumsum(new, dtype=np.int32) - 1
    r_start = np.flatnonzero(new)
    del new
    rkey = rkey[r_start]
    req_unit_start = a_start[r_start]
    base = kf.shift["cu"]
    def field(name):
        return (rkey >> (kf.shift[name] - base)) & ((1 << kf.bits[name]) - 1)
    return {
        "fg_unit": fg_unit, "fg_label": fg_label, "fg_count": fg_count,
        "unit_access": unit_access, "unit_lanes": unit_lanes.astype(np.int32), "unit_bit": unit_bit,
        "acc_line": acc_line, "acc_mask": acc_mask, "acc_request": acc_request,
        "req_cu": field("cu"), "req_slot": field("slot"), "req_batch": field("batch"),
        "req_lanes": (np.add.reduceat(unit_lanes, req_unit_start) if r_start.size else np.zeros(0)).astype(np.int32),
        "req_lines": np.diff(np.append(r_start, acc_line.size)).astype(np.int32),
        "req_units": np.diff(np.append(req_unit_start, unit_bit.size)).astype(np.int32),
    }


@jit
def _coalesce_counts(key, unit_shift, sector_shift, line_bits):
    """The numbers of units, L1 accesses and requests among the sorted keys."""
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


@jit
def _coalesce_loop(key, unit_shift, sector_shift, line_bits, label_mask, units, accesses, requests):
    """:func:`_coalesce`'s arrays (request fields still packed in ``req_key``), in one pass over the keys."""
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


#: The arrays of :func:`_coalesce_loop`, in order.
_COALESCED = ("fg_unit", "fg_label", "fg_count", "unit_access", "unit_lanes", "unit_bit", "acc_line", "acc_mask",
              "acc_request", "req_key", "req_lanes", "req_lines", "req_units")


def _coalesce_compiled(key: np.ndarray, kf: _KeyFields, sector_shift: int) -> dict[str, np.ndarray]:
    """:func:`_coalesce`'s arrays (same dtypes): the sizes from one compiled pass, the arrays from a second."""
    unit_shift, line_bits = kf.shift["unit"], kf.bits["unit"] - sector_shift
    sizes = _coalesce_counts(key, unit_shift, sector_shift, line_bits)
    t = dict(zip(_COALESCED, _coalesce_loop(key, unit_shift, sector_shift, line_bits, (1 << kf.bits["label"]) - 1,
                                            *sizes)))
    t["fg_label"] = t["fg_label"].astype(np.uint8 if kf.bits["label"] <= 8 else np.int32)
    req_key, base = t.pop("req_key"), kf.shift["cu"]
    for name in ("cu", "slot", "batch"):
        t[f"req_{name}"] = (req_key >> (kf.shift[name] - base)) & ((1 << kf.bits[name]) - 1)
    return t


def _simulate_hierarchy(acc_line: np.ndarray, acc_mask: np.ndarray, acc_cu: np.ndarray, preset: Preset) -> dict:
    """L1 on every access, then L2 on the accesses with L1 misses, in the same (global) order."""
    l1, l2 = preset.l1, preset.l2
    l1_instance = (acc_cu // preset.l1_shared_by).astype(np.int32)
    l1_hit, l1_missed = simulate_lines(l1_instance * l1.sets + acc_line % l1.sets, acc_line, acc_mask, l1)
    to_l2 = np.flatnonzero(l1_missed)
    l2_requested = np.zeros(acc_line.size, dtype=np.uint64)
    l2_requested[to_l2] = _to_l2_units(l1_missed[to_l2], preset)
    line = acc_line[to_l2]
    set_index = (acc_cu[to_l2] // preset.l2_group) * l2.sets + line % l2.sets
    hit_sub, missed_sub = simulate_lines(set_index, line, l2_requested[to_l2], l2)
    l2_hit = np.zeros(acc_line.size, dtype=bool)
    l2_hit[to_l2] = hit_sub
    l2_missed = np.zeros(acc_line.size, dtype=np.uint64)
    l2_missed[to_l2] = missed_sub
    return {
        "l1_instance": l1_instance, "l1_hit": l1_hit, "l1_missed": l1_missed, "l2_requested": l2_requested,
        "l2_hit": l2_hit, "l2_missed": l2_missed,
        "dram_bytes": np.bitwise_count(l2_missed).astype(np.int32) * np.int32(l2.fill_bytes),
    }


def _l2_covers(preset: Preset) -> np.ndarray:
    """Per L1 fill unit of a line: the mask of L2 fill units covering it (uint64)."""
    f1, f2 = preset.l1.fill_bytes, preset.l2.fill_bytes
    return np.array([_l2_cover(b, f1, f2) for b in range(preset.l1.sectors_per_line)], dtype=np.uint64)


@jit
def _popcount(x):
    count = 0
    while x:
        x &= x - np.uint64(1)
        count += 1
    return count


@jit
def _hierarchy_loop(acc_line, acc_mask, acc_cu, l1_of_cu, l1_ways, l1_sets, l1_sectored, l2_of_cu, l2_ways,
                    l2_sets, l2_sectored, cover, l1_units, l2_fill_bytes, l1_instances, l2_instances):
    """:func:`_simulate_hierarchy`'s arrays: each access through its L1 set, and on a miss through its L2 set."""
    n = acc_line.size
    l1_pow2, l2_pow2 = (l1_sets & (l1_sets - 1)) == 0, (l2_sets & (l2_sets - 1)) == 0
    width1, width2 = _width(l1_ways), _width(l2_ways)
    tags1, stamps1, valid1 = _new_sets(l1_instances * l1_sets, l1_ways, width1)
    tags2, stamps2, valid2 = _new_sets(l2_instances * l2_sets, l2_ways, width2)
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
        hit, missed = _access(tags1, stamps1, valid1, instance * l1_sets + in_set, width1, tag, acc_mask[i],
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
        hit, missed2 = _access(tags2, stamps2, valid2, l2_of_cu[cu] * l2_sets + in_set, width2, tag, want2,
                               l2_sectored, i)
        l2_hit[i] = hit
        l2_missed[i] = missed2
        dram_bytes[i] = _popcount(missed2) * l2_fill_bytes
    return l1_instance, l1_hit, l1_missed, l2_requested, l2_hit, l2_missed, dram_bytes


def _simulate_hierarchy_compiled(acc_line: np.ndarray, acc_mask: np.ndarray, acc_cu: np.ndarray,
                                 preset: Preset) -> dict:
    """:func:`_simulate_hierarchy`'s dict in one compiled pass (L1, then L2 on each L1 miss, in order)."""
    l1, l2 = preset.l1, preset.l2
    cus = np.arange(preset.compute_units, dtype=np.int64)
    out = _hierarchy_loop(
        np.ascontiguousarray(acc_line, dtype=np.int64), np.ascontiguousarray(acc_mask, dtype=np.uint64),
        np.ascontiguousarray(acc_cu, dtype=np.int64), cus // preset.l1_shared_by, l1.ways, l1.sets,
        l1.sectors_per_line > 1, cus // preset.l2_group, l2.ways, l2.sets, l2.sectors_per_line > 1,
        _l2_covers(preset), l1.sectors_per_line, l2.fill_bytes, -(-preset.compute_units // preset.l1_shared_by),
        -(-preset.compute_units // preset.l2_group))
    names = ("l1_instance", "l1_hit", "l1_missed", "l2_requested", "l2_hit", "l2_missed", "dram_bytes")
    return dict(zip(names, out))


def _to_l2_units(l1_mask: np.ndarray, preset: Preset) -> np.ndarray:
    """L1 fill-unit masks of a line -> masks of the L2 fill units covering the same bytes."""
    f1, f2 = preset.l1.fill_bytes, preset.l2.fill_bytes
    out = np.zeros(l1_mask.size, dtype=np.uint64)
    for bit in range(preset.l1.sectors_per_line):
        has = (l1_mask >> np.uint64(bit)) & np.uint64(1)
        out |= has * np.uint64(_l2_cover(bit, f1, f2))
    return out


def _l2_cover(bit: int, f1: int, f2: int) -> int:
    """Mask of the L2 fill units overlapping L1 fill unit ``bit`` of a line."""
    if f1 >= f2:
        r = f1 // f2
        return ((1 << r) - 1) << (bit * r)
    return 1 << (bit // (f2 // f1))


def _unit_outcomes(u_bit, unit_access, l1_missed, l2_missed, preset: Preset):
    """Per (request, L1 fill unit): L1 hit, L2 hit, bytes from L2 and DRAM bytes attributed to it."""
    f1, f2 = preset.l1.fill_bytes, preset.l2.fill_bytes
    bit = u_bit.astype(np.uint64)
    missed = ((l1_missed[unit_access] >> bit) & np.uint64(1)).astype(bool)
    cover = np.array([_l2_cover(b, f1, f2) for b in range(preset.l1.sectors_per_line)], dtype=np.uint64)
    x2_here = l2_missed[unit_access]
    x2_here &= cover[u_bit]
    l2_hit = missed & (x2_here == 0)
    if f1 >= f2:
        dram = np.bitwise_count(x2_here).astype(np.float64)
        dram *= f2
    else:
        # an L2 fill unit holds r L1 units: its bytes go equally to the missed ones among them
        r = f2 // f1
        group = np.array([((1 << r) - 1) << ((b // r) * r) for b in range(preset.l1.sectors_per_line)], dtype=np.uint64)
        sharing = np.bitwise_count(l1_missed[unit_access] & group[u_bit])
        dram = np.where(x2_here != 0, f2 / np.maximum(sharing, 1), 0.0)
    dram[~missed] = 0.0
    return ~missed, l2_hit, missed * float(f1), dram


@jit
def _outcomes_loop(u_bit, unit_access, l1_missed, l2_missed, cover, group, f1, f2):
    """:func:`_unit_outcomes`'s four arrays, one unit after another."""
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
            dram[i] = float(_popcount(x2)) * f2
        elif x2 != zero:
            sharing = _popcount(l1_missed[a] & group[bit])
            dram[i] = f2 / float(max(sharing, 1))
        else:
            dram[i] = 0.0
    return l1_hit, l2_hit, l2_bytes, dram


def _unit_outcomes_compiled(u_bit, unit_access, l1_missed, l2_missed, preset: Preset):
    """:func:`_unit_outcomes`'s arrays from one compiled pass."""
    f1, f2 = preset.l1.fill_bytes, preset.l2.fill_bytes
    r = max(f2 // f1, 1)
    group = np.array([((1 << r) - 1) << ((b // r) * r) for b in range(preset.l1.sectors_per_line)], dtype=np.uint64)
    return _outcomes_loop(u_bit, unit_access, l1_missed, l2_missed, _l2_covers(preset), group, int(f1), int(f2))
