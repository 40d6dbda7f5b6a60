"""Cache-behaviour report of one traced launch: overall and per view-depth bin.

Every fetch belongs to the work-item (pixel) that issued it; :data:`ATTRIBUTION`
says how shared cache lines are split (every report carries it).  Pixels are
binned by their own depth ``depth[y, x]`` (log-spaced bins over the valid
range); pixels with no surface (inf, NaN, <= 0) are in no bin but in
``overall``.  Sums over the bins plus the unbinned rest equal the totals.
"""

from __future__ import annotations

import numbers

import numpy as np

from .._checks import as_image
from ..errors import InputError
from . import _jit
from ._jit import jit
from .issue import Replay, check_trace, integer_fields, issue_order, make_geometry, replay_checked
from .layout import BUFFER_NAMES, DEFAULT_TEXEL_BYTES, FIRST_MIP_BUFFER, buffer_level
from .presets import preset as lookup_preset
from .reuse import COLD, counting_order, miss_ratio_curve, reuse_histogram, stack_distances

ATTRIBUTION = (
    "Hit rates are per fetch: a fetch hits L1 when its L1 fill unit (sector, or line if unsectored) hit in its "
    "request; l2_hit_rate is, over the fetches that missed L1, the fraction whose unit L2 supplied. Traffic is split "
    "equally among the fetches of a request that asked for the same unit: bytes from L2 = missed L1 units x their "
    "size; DRAM bytes = missed L2 units x their size, an L2 unit shared by several missed L1 units split equally "
    "among them. A request counts in a bin by the fraction of its lanes there (lines and sectors per request are "
    "means weighted so); a work-group's unique L1 lines count in a bin by the fraction of its fetches there. "
    "footprint_texels is the mean, over pixels with fetches, of the bounding-box area of the pixel's fetches, "
    "summed over the texture levels they read (IBAO's surfel mip levels, each in its own texels)."
)

BIN_KEYS = (
    "depth_lo", "depth_hi", "pixels", "fetches_per_pixel", "footprint_texels", "l1_hit_rate", "l2_hit_rate",
    "dram_bytes_per_pixel", "lines_per_request", "sectors_per_request", "l2_bytes_per_pixel",
    "unique_lines_per_work_group",
)


def depth_bin_edges(depth: np.ndarray, bins: int) -> np.ndarray:
    """Log-spaced edges over the valid depths (empty if none; one bin if all equal)."""
    valid = depth[np.isfinite(depth) & (depth > 0)]
    if valid.size == 0:
        return np.zeros(0)
    lo, hi = float(valid.min()), float(valid.max())
    if lo == hi:
        return np.array([lo, hi])
    return np.geomspace(lo, hi, bins + 1)


def pixel_bins(depth: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Bin of each pixel, ``len(edges) - 1`` (= no bin) for invalid depths."""
    n_bins = max(edges.size - 1, 0)
    out = np.full(depth.shape, n_bins, dtype=np.int64)
    valid = np.isfinite(depth) & (depth > 0)
    if n_bins:
        b = np.searchsorted(edges, depth[valid], side="right") - 1
        out[valid] = np.clip(b, 0, n_bins - 1)
    return out


def build_report(trace, depth, *, local_size, preset, global_size=None, depth_bins: int = 8,
                 reuse: bool = True, texel_bytes: tuple[int, ...] = DEFAULT_TEXEL_BYTES) -> dict:
    """Replay a fetch trace through a preset and summarise it by view depth.

    Parameters
    ----------
    trace : structured ndarray
        One row per fetch (fields item, fetch, x, y, buffer), sorted by
        (item, fetch) — the format the traced kernels write.
    depth : (H, W) array
        Linear view depth of the traced image (world units); binning only.
    local_size : (int, int)
        Work-group size (lx, ly) of the traced launch.
    preset : str or Preset
        Cache hierarchy (see ``presets.PRESETS``).
    global_size : (int, int), optional
        NDRange size; default the image rounded up to ``local_size``.
    depth_bins : int
        Number of log-spaced depth bins (default 8).
    texel_bytes : tuple of int
        Bytes per texel of buffers 0, 1, 2 (depth, normals, AO).
    reuse : bool
        Compute the exact reuse-distance histogram and miss-ratio curve
        (``overall["reuse"]``, None when False; about 1 s per million L1
        accesses).

    Returns
    -------
    dict
        JSON-serialisable: ``preset``, ``issue_order``, ``attribution``,
        ``geometry``, ``overall`` and ``by_depth`` (a list of bins with the
        keys in :data:`BIN_KEYS`).  Rates and per-pixel figures are None where
        their denominator is 0.
    """
    p = lookup_preset(preset)
    depth = as_image(depth, "depth", ndim=2)
    if isinstance(depth_bins, bool) or not isinstance(depth_bins, numbers.Integral) or depth_bins < 1:
        raise InputError(f"depth_bins must be a positive integer, got {depth_bins!r}")
    height, width = depth.shape
    geo = make_geometry(width, height, local_size, global_size)
    arr = check_trace(trace, geo)
    edges = depth_bin_edges(depth, int(depth_bins))
    n_bins = max(edges.size - 1, 0)
    per_pixel = pixel_bins(depth, edges)
    labels = np.full((geo.global_y, geo.global_x), n_bins, dtype=np.int64)
    labels[:height, :width] = per_pixel
    labels = labels.ravel()

    rp = replay_checked(arr, geo, p, labels, n_bins + 1, texel_bytes)
    sums = _label_sums(rp, n_bins + 1, geo.groups)
    foot_sum, foot_items = _footprints(arr, labels, n_bins + 1)
    pixels = np.bincount(per_pixel.ravel(), minlength=n_bins + 1)
    by_depth = [
        {"depth_lo": float(edges[b]), "depth_hi": float(edges[b + 1]), "pixels": int(pixels[b]),
         **_metrics({k: v[b] for k, v in sums.items()}, pixels[b], foot_sum[b], foot_items[b])}
        for b in range(n_bins)
    ]
    overall = {"pixels": width * height, "valid_pixels": int(pixels[:n_bins].sum()), "work_items": geo.items,
               "work_groups": geo.groups, "fetches": int(sums["fetches"].sum()),
               **_metrics({k: v.sum() for k, v in sums.items()}, width * height, foot_sum.sum(), foot_items.sum()),
               **_cache_totals(rp, p), "reuse": _reuse(rp, p) if reuse else None}
    return {
        "preset": p.describe(),
        "issue_order": issue_order(p, geo),
        "attribution": ATTRIBUTION,
        "geometry": {"width": width, "height": height, "local_size": [geo.local_x, geo.local_y],
                     "global_size": [geo.global_x, geo.global_y], "address_map": rp.address_map.describe()},
        "overall": overall,
        "by_depth": by_depth,
    }


def _label_sums(rp: Replay, n_labels: int, n_groups: int) -> dict[str, np.ndarray]:
    """Per-label sums of every additive quantity (arrays of length n_labels).

    The compiled engine adds the same terms in the same order (:func:`_label_sums_compiled`): the same floats.
    (An empty trace stays here: ``np.bincount`` of nothing gives integer zeros.)
    """
    if _jit.enabled() and rp.fg_count.size:
        return _label_sums_compiled(rp, n_labels, _unique_lines_per_group(rp, n_groups))

    def per_label(weights):
        return np.bincount(rp.fg_label, weights=weights, minlength=n_labels)

    count = rp.fg_count.astype(np.float64)
    unit = rp.fg_unit
    out = {"fetches": per_label(count),
           "l1_hit_fetches": per_label(np.where(rp.unit_l1_hit[unit], count, 0.0)),
           "l2_hit_fetches": per_label(np.where(rp.unit_l2_hit[unit], count, 0.0))}
    share = count / rp.unit_lanes[unit]  # this fetch's share of its unit's traffic
    out["l2_bytes"] = per_label(share * rp.unit_l2_bytes[unit])
    out["dram_bytes"] = per_label(share * rp.unit_dram_bytes[unit])
    del share
    request = rp.acc_request[rp.unit_access[unit]]
    req_share = count / rp.req_lanes[request]  # this lane's share of its request
    out["requests"] = per_label(req_share)
    out["request_lines"] = per_label(req_share * rp.req_lines[request])
    out["request_sectors"] = per_label(req_share * rp.req_units[request])
    del req_share
    group = rp.req_group[request]
    del request
    group_share = count / np.bincount(group, weights=count, minlength=n_groups)[group]
    out["groups"] = per_label(group_share)
    out["group_lines"] = per_label(group_share * _unique_lines_per_group(rp, n_groups)[group])
    return out


@jit
def _label_sums_loop(fg_label, fg_count, fg_unit, unit_access, unit_lanes, unit_l1_hit, unit_l2_hit, unit_l2_bytes,
                     unit_dram_bytes, acc_request, req_lanes, req_lines, req_units, req_group, group_lines, n_labels):
    """The ten sums of :func:`_label_sums`, in rows; each term as NumPy computes it, added in the same order."""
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


#: The rows of :func:`_label_sums_loop`, in order.
LABEL_SUMS = ("fetches", "l1_hit_fetches", "l2_hit_fetches", "l2_bytes", "dram_bytes", "requests", "request_lines",
              "request_sectors", "groups", "group_lines")


def _label_sums_compiled(rp: Replay, n_labels: int, group_lines: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`_label_sums`'s dict from one pass over the requests and one over the fetch groups."""
    sums = _label_sums_loop(rp.fg_label, rp.fg_count, rp.fg_unit, rp.unit_access, rp.unit_lanes, rp.unit_l1_hit,
                            rp.unit_l2_hit, rp.unit_l2_bytes, rp.unit_dram_bytes, rp.acc_request, rp.req_lanes,
                            rp.req_lines, rp.req_units, rp.req_group,
                            np.ascontiguousarray(group_lines, dtype=np.float64), int(n_labels))
    return dict(zip(LABEL_SUMS, sums))


def _unique_lines_per_group(rp: Replay, n_groups: int) -> np.ndarray:
    """Distinct L1 lines that each work-group's requests access (float64, one per work-group)."""
    if _jit.enabled():
        lines = _unique_lines_compiled(rp.req_group, rp.req_lines, rp.acc_line, n_groups)
        if lines is not None:
            return lines
    group = rp.req_group[rp.acc_request]
    line_bits = int(rp.acc_line.max()).bit_length() if rp.acc_line.size else 1
    if line_bits + max(n_groups - 1, 1).bit_length() <= 63:
        pairs = np.sort((group << line_bits) | rp.acc_line)
    else:  # pragma: no cover - address spaces beyond 2**40 lines
        pairs = np.unique(np.stack([group, rp.acc_line]), axis=1)[0]
    first = np.ones(pairs.size, dtype=bool)
    first[1:] = pairs[1:] != pairs[:-1]
    return np.bincount(pairs[first] >> line_bits, minlength=n_groups).astype(np.float64)


@jit
def _group_lines_loop(req_group, req_lines, acc_line, n_groups, width):
    """Distinct lines per work-group: requests by a counting sort by work-group, lines marked in a table."""
    n = req_group.size
    first = np.zeros(n + 1, np.int64)  # request r's L1 accesses are [first[r], first[r + 1])
    for r in range(n):
        first[r + 1] = first[r] + req_lines[r]
    order, end = counting_order(req_group, n_groups)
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


def _unique_lines_compiled(req_group: np.ndarray, req_lines: np.ndarray, acc_line: np.ndarray,
                           n_groups: int) -> np.ndarray | None:
    """:func:`_unique_lines_per_group`, compiled; None where a table of every line would be too sparse."""
    width = int(acc_line.max()) + 1 if acc_line.size else 1
    if width > 8 * acc_line.size + (1 << 22) or n_groups >= 2**31:
        return None
    return _group_lines_loop(req_group, req_lines, acc_line, int(n_groups), width)


def _footprints(arr: np.ndarray, labels: np.ndarray, n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """Per label: summed bounding-box area (texels) of each item's fetches, and items with fetches.

    An item's area is the sum, over the texture levels it reads (0: depth, normals and AO; m: IBAO's mip
    level m, in its own texels), of the bounding box of its fetches on that level, levels in ascending order.
    """
    if arr.size == 0:
        return np.zeros(n_labels), np.zeros(n_labels, dtype=np.int64)
    if _jit.enabled() and integer_fields(arr):
        return _footprints_compiled(arr, labels, n_labels)
    item = arr["item"]
    item_starts = np.flatnonzero(np.r_[True, item[1:] != item[:-1]])
    level = buffer_level(arr["buffer"])
    order = np.argsort(item.astype(np.int64) * len(BUFFER_NAMES) + level, kind="stable")
    group = item.astype(np.int64)[order] * len(BUFFER_NAMES) + level[order]
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    x, y = arr["x"][order], arr["y"][order]
    width = np.maximum.reduceat(x, starts).astype(np.int64) - np.minimum.reduceat(x, starts) + 1
    height = np.maximum.reduceat(y, starts).astype(np.int64) - np.minimum.reduceat(y, starts) + 1
    area = np.bincount(labels[item[order][starts]], weights=(width * height).astype(np.float64), minlength=n_labels)
    return area, np.bincount(labels[item[item_starts]], minlength=n_labels)


@jit
def _footprints_loop(trace, labels, n_labels, levels, first_mip):
    """:func:`_footprints`'s sums, in one pass over the trace's runs of equal items."""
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
        for level in range(levels):  # ascending, as _footprints adds them
            if seen[level]:
                area[label] += np.float64((x1[level] - x0[level] + 1) * (y1[level] - y0[level] + 1))
        items[label] += 1
    return area, items


def _footprints_compiled(arr: np.ndarray, labels: np.ndarray, n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_footprints`'s (area, items) of a trace with integer fields, compiled."""
    return _footprints_loop(arr, np.ascontiguousarray(labels, dtype=np.int64), int(n_labels), len(BUFFER_NAMES),
                            FIRST_MIP_BUFFER)


def _ratio(num, den):
    return None if den == 0 else float(num / den)


def _metrics(s: dict, pixels, foot_sum, foot_items) -> dict:
    """The per-bin figures from one label's (or all labels') sums."""
    l1_misses = s["fetches"] - s["l1_hit_fetches"]
    return {
        "fetches_per_pixel": _ratio(s["fetches"], pixels),
        "footprint_texels": _ratio(foot_sum, foot_items),
        "pixels_with_fetches": int(foot_items),
        "l1_hit_rate": _ratio(s["l1_hit_fetches"], s["fetches"]),
        "l2_hit_rate": _ratio(s["l2_hit_fetches"], l1_misses) if l1_misses > 0.5 else None,
        "dram_bytes_per_pixel": _ratio(s["dram_bytes"], pixels),
        "l2_bytes_per_pixel": _ratio(s["l2_bytes"], pixels),
        "lines_per_request": _ratio(s["request_lines"], s["requests"]),
        "sectors_per_request": _ratio(s["request_sectors"], s["requests"]),
        "unique_lines_per_work_group": _ratio(s["group_lines"], s["groups"]),
    }


def _cache_totals(rp: Replay, p) -> dict:
    """What each cache level saw, counted as the cache counts it."""
    l1_req = int(np.bitwise_count(rp.acc_l1_requested).sum())
    l1_miss = int(np.bitwise_count(rp.acc_l1_missed).sum())
    to_l2 = rp.acc_l1_missed != 0
    l2_req = int(np.bitwise_count(rp.acc_l2_requested).sum())
    l2_miss = int(np.bitwise_count(rp.acc_l2_missed).sum())
    n_l1, n_l2 = int(rp.acc_line.size), int(to_l2.sum())
    return {
        "requests": int(rp.req_lanes.size),
        "l1": {"accesses": n_l1, "line_hit_rate": _ratio(int(rp.acc_l1_line_hit.sum()), n_l1),
               "sectors_requested": l1_req, "sector_hit_rate": _ratio(l1_req - l1_miss, l1_req),
               "fill_bytes": p.l1.fill_bytes},
        "l2": {"accesses": n_l2, "line_hit_rate": _ratio(int(rp.acc_l2_line_hit[to_l2].sum()), n_l2),
               "sectors_requested": l2_req, "sector_hit_rate": _ratio(l2_req - l2_miss, l2_req),
               "fill_bytes": p.l2.fill_bytes},
        "bytes_from_l2": l1_miss * p.l1.fill_bytes,
        "dram_bytes": int(rp.acc_dram_bytes.sum()),
    }


def _reuse(rp: Replay, p) -> dict:
    """Reuse distances of the L1 line accesses, each L1 instance its own stream."""
    dist = stack_distances(rp.acc_l1_instance, rp.acc_line)
    dist[dist < 0] = COLD
    return {
        "stream": "L1 accesses (one per line per request), distances within each L1 instance, in lines",
        "line_bytes": p.l1.line_bytes,
        "l1_capacity_lines": p.l1.lines,
        "histogram": reuse_histogram(dist),
        "miss_ratio_curve": miss_ratio_curve(dist),
    }
