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

from . import compiled
from .cache import simulate_lines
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
    if compiled.enabled() and integer_fields(arr):  # one compiled pass for all
        summary = compiled.trace_summary(arr)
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
    if arr.size and int(arr["buffer"].max()) >= len(amap.texel_bytes):
        raise ValueError(f"the trace reads buffer {int(arr['buffer'].max())} but texel_bytes names "
                         f"{len(amap.texel_bytes)} buffers")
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
    fast = compiled.enabled() and arr.size > 0  # the same arrays from compiled passes (compiled.py)
    key = compiled.issue_keys(arr, item_key, amap, kf, l1.fill_bytes) if fast else None
    if key is None:
        key = _sort_keys(arr, item_key, amap, kf, l1.fill_bytes)
    else:
        key.sort()
    t = compiled.coalesce(key, kf, sector_shift) if fast else _coalesce(key, kf, sector_shift)
    del key
    req_group = t["req_cu"] + preset.compute_units * (t["req_batch"] * preset.resident_groups + t["req_slot"])
    fast &= max(l1.ways, preset.l2.ways) <= compiled.MAX_WAYS
    simulate, outcomes = (_compiled_hierarchy, _compiled_outcomes) if fast else (_simulate_hierarchy, _unit_outcomes)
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


def _compiled_hierarchy(acc_line: np.ndarray, acc_mask: np.ndarray, acc_cu: np.ndarray, preset: Preset) -> dict:
    """:func:`_simulate_hierarchy`'s dict from the compiled engine (compiled.py)."""
    return compiled.hierarchy(acc_line, acc_mask, acc_cu, preset, _l2_covers(preset))


def _compiled_outcomes(u_bit, unit_access, l1_missed, l2_missed, preset: Preset):
    """:func:`_unit_outcomes`'s arrays from the compiled engine (compiled.py)."""
    f1, f2 = preset.l1.fill_bytes, preset.l2.fill_bytes
    r = max(f2 // f1, 1)
    group = np.array([((1 << r) - 1) << ((b // r) * r) for b in range(preset.l1.sectors_per_line)], dtype=np.uint64)
    return compiled.unit_outcomes(u_bit, unit_access, l1_missed, l2_missed, _l2_covers(preset), group, f1, f2)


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
