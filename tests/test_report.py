"""Issue order, the cache hierarchy and reports: against a plain-Python reference and hand-computed values."""

import json
from collections import OrderedDict, defaultdict
from dataclasses import replace

import numpy as np
import pytest

from ibao_cl.profiler import (
    PRESETS,
    TRACE_DTYPE,
    AddressMap,
    BlockLinearLayout,
    Cache,
    LinearLayout,
    MicroTileLayout,
    Preset,
    build_report,
    make_geometry,
    preset,
    replay,
)
from ibao_cl.profiler.presets import host_cpu
from ibao_cl.profiler.report import BIN_KEYS


def make_trace(rows):
    """rows: (item, x, y, buffer) in (item, fetch) order; fetch indices are numbered per item."""
    t = np.zeros(len(rows), dtype=TRACE_DTYPE)
    counts = defaultdict(int)
    for i, (item, x, y, b) in enumerate(rows):
        t[i] = (item, counts[item], x, y, b)
        counts[item] += 1
    return t


def tiny_preset(**kw):
    base = dict(name="tiny", part="test part", compute_units=1, resident_groups=1, wavefront=64,
                l1=Cache(64, 64 * 16, 16), l2=Cache(64, 64 * 64, 16), layout=LinearLayout(), notes="")
    base.update(kw)
    return Preset(**base)


# --- a plain-Python statement of the issue order and the hierarchy --------------------------------

def reference_replay(trace, width, height, local, p):
    """Per L1 access, in issue order: (cu, line, l1_line_hit, l1_missed, l2_line_hit, l2_missed)."""
    geo = make_geometry(width, height, local)
    amap = AddressMap(width, height, p.layout)
    f1, f2, line_bytes = p.l1.fill_bytes, p.l2.fill_bytes, p.l1.line_bytes
    requests = defaultdict(set)
    for item, fetch, x, y, b in trace.tolist():
        gx, gy = item % geo.global_x, item // geo.global_x
        group = (gy // geo.local_y) * geo.groups_x + gx // geo.local_x
        lid = (gy % geo.local_y) * geo.local_x + gx % geo.local_x
        cu, k = group % p.compute_units, group // p.compute_units
        batch, slot, wave = k // p.resident_groups, k % p.resident_groups, lid // p.wavefront
        if p.wave_order == "interleaved":
            when = (batch, fetch, slot, wave, cu)
        else:
            when = (batch, slot, wave, fetch, cu)
        requests[when].add(int(amap.addresses([x], [y], [b])[0]) // f1)
    l1_state, l2_state, out = defaultdict(OrderedDict), defaultdict(OrderedDict), []

    def access(state, key, ways, line, mask):
        lru = state[key]
        if line in lru:
            lru.move_to_end(line)
            missed = mask & ~lru[line]
            lru[line] |= mask
            return True, missed
        if len(lru) == ways:
            lru.popitem(last=False)
        lru[line] = mask
        return False, mask

    for when in sorted(requests):
        cu = when[-1]
        lines = defaultdict(int)
        for unit in requests[when]:
            lines[unit * f1 // line_bytes] |= 1 << (unit * f1 % line_bytes // f1)
        for line in sorted(lines):
            hit1, missed1 = access(l1_state, (cu // p.l1_shared_by, line % p.l1.sets), p.l1.ways, line, lines[line])
            hit2, missed2 = None, 0
            if missed1:
                mask2 = 0
                for s in range(p.l1.sectors_per_line):
                    if missed1 >> s & 1:
                        for s2 in range(s * f1 // f2, ((s + 1) * f1 - 1) // f2 + 1):
                            mask2 |= 1 << s2
                hit2, missed2 = access(l2_state, (cu // p.l2_group, line % p.l2.sets), p.l2.ways, line, mask2)
            out.append((cu, line, hit1, missed1, hit2, missed2))
    return out


def compare_with_reference(trace, width, height, local, p):
    rp = replay(trace, width=width, height=height, local_size=local, preset=p)
    want = reference_replay(trace, width, height, local, p)
    assert rp.acc_line.size == len(want)
    cu, line, hit1, missed1, hit2, missed2 = zip(*want) if want else ([],) * 6
    np.testing.assert_array_equal(rp.req_cu[rp.acc_request], cu)
    np.testing.assert_array_equal(rp.acc_line, line)
    np.testing.assert_array_equal(rp.acc_l1_line_hit, hit1)
    np.testing.assert_array_equal(rp.acc_l1_missed, missed1)
    to_l2 = np.array([h is not None for h in hit2], dtype=bool)
    np.testing.assert_array_equal(rp.acc_l1_missed != 0, to_l2)
    np.testing.assert_array_equal(rp.acc_l2_line_hit[to_l2], np.array(hit2, dtype=object)[to_l2].astype(bool))
    np.testing.assert_array_equal(rp.acc_l2_missed, missed2)
    assert rp.acc_dram_bytes.sum() == sum(bin(m).count("1") for m in missed2) * p.l2.fill_bytes
    return rp


def random_trace(rng, width, height, local, max_fetches=6, radius=6):
    geo = make_geometry(width, height, local)
    rows = []
    for gy in range(height):
        for gx in range(width):
            item = gy * geo.global_x + gx
            for _ in range(int(rng.integers(0, max_fetches + 1))):
                x = int(np.clip(gx + rng.integers(-radius, radius + 1), 0, width - 1))
                y = int(np.clip(gy + rng.integers(-radius, radius + 1), 0, height - 1))
                rows.append((item, x, y, int(rng.integers(0, 3))))
    return make_trace(rows)


HIERARCHIES = [
    tiny_preset(compute_units=3, resident_groups=2, wavefront=8, l1=Cache(64, 512, 2), l2=Cache(64, 2048, 4)),
    tiny_preset(compute_units=2, resident_groups=3, wavefront=16, l1=Cache(128, 1024, 4, 32),
                l2=Cache(128, 4096, 4, 32), layout=BlockLinearLayout(2)),
    tiny_preset(compute_units=4, l1_shared_by=2, wavefront=32, l1=Cache(128, 1024, 2, 64),
                l2=Cache(128, 2048, 2, 32), layout=MicroTileLayout(8)),
    tiny_preset(compute_units=2, wavefront=4, l1=Cache(128, 512, 4), l2=Cache(128, 4096, 2, 32), l2_shared_by=1,
                wave_order="sequential"),
    tiny_preset(compute_units=2, resident_groups=2, wavefront=8, l1=Cache(64, 1024, 2, 16), l2=Cache(64, 1024, 16)),
]


@pytest.mark.parametrize("p", HIERARCHIES, ids=lambda p: f"{p.compute_units}cu-{p.l1.sector_bytes}-{p.wave_order}")
def test_hierarchy_matches_reference(p):
    for seed in range(4):
        rng = np.random.default_rng(seed)
        width, height = int(rng.integers(5, 30)), int(rng.integers(5, 20))
        local = [(4, 4), (8, 4), (8, 8)][seed % 3]
        compare_with_reference(random_trace(rng, width, height, local), width, height, local, p)


def test_requests_and_lines_per_request():
    # 16 x 8 image, two 8 x 8 groups, waves of 32 = 4 rows of 8 lanes; each pixel reads its own depth.
    # Linear layout, pitch 64 B: each 8-texel row of a wave lies in one 64 B line -> 4 lines per request;
    # group 1 (x 8..15) reads the other halves of the lines group 0 (x 0..7) brought in.
    width, height = 16, 8
    trace = make_trace([(y * 16 + x, x, y, 0) for y in range(8) for x in range(16)])
    rp = replay(trace, width=width, height=height, local_size=(8, 8), preset=tiny_preset(wavefront=32))
    assert rp.req_lanes.tolist() == [32, 32, 32, 32]
    assert rp.req_lines.tolist() == [4, 4, 4, 4]
    assert rp.req_group.tolist() == [0, 0, 1, 1]
    assert rp.acc_l1_line_hit.tolist() == [False] * 8 + [True] * 8
    # 64 lanes in one wave, every lane reading the same texel: one request, one line, one L1 access
    same = make_trace([(y * 8 + x, 3, 3, 1) for y in range(8) for x in range(8)])
    rp = replay(same, width=8, height=8, local_size=(8, 8), preset=tiny_preset())
    assert rp.req_lanes.tolist() == [64] and rp.req_lines.tolist() == [1] and rp.unit_lanes.tolist() == [64]


def test_wave_order_interleaved_vs_sequential():
    # one 8 x 2 group, waves of 8 (one per row), two fetches per lane; fetch k of wave w reads row 2w + k
    # of a 4-row texture, 8 texels = 32 B = one 32 B line, so the line number names (w, k).
    trace = make_trace([(w * 8 + x, x, 2 * w + k, 0) for w in range(2) for x in range(8) for k in range(2)])
    p = tiny_preset(wavefront=8, l1=Cache(32, 32 * 16, 16), l2=Cache(32, 32 * 64, 16))
    rp = replay(trace, width=8, height=4, local_size=(8, 2), preset=p)
    assert rp.acc_line.tolist() == [0, 2, 1, 3]  # (w, k) = (0,0) (1,0) (0,1) (1,1)
    rp = replay(trace, width=8, height=4, local_size=(8, 2), preset=replace(p, wave_order="sequential"))
    assert rp.acc_line.tolist() == [0, 1, 2, 3]  # (0,0) (0,1) (1,0) (1,1)


def test_compute_units_round_robin_and_batches():
    # 4 groups of 1 item on 2 CUs with 1 resident group: groups 0,1 in batch 0 (CU 0, CU 1), 2,3 in batch 1
    trace = make_trace([(g, g, 0, 0) for g in range(4)])
    p = tiny_preset(compute_units=2, wavefront=1)
    rp = replay(trace, width=4, height=1, local_size=(1, 1), preset=p)
    assert rp.req_cu.tolist() == [0, 1, 0, 1] and rp.req_group.tolist() == [0, 1, 2, 3]


def tiny_report_inputs():
    # 8 x 8 image, one 8 x 8 group, one wave of 64; each pixel reads its own depth texel twice.
    # Linear, 8 texels x 4 B = 32 B per row: one 64 B line holds two rows, 4 lines in all.
    trace = make_trace([(y * 8 + x, x, y, 0) for y in range(8) for x in range(8) for _ in range(2)])
    depth = np.ones((8, 8), dtype=np.float32)
    depth[:, 4:] = 10.0
    return trace, depth


def test_report_values_by_hand():
    trace, depth = tiny_report_inputs()
    report = build_report(trace, depth, local_size=(8, 8), preset=tiny_preset(), depth_bins=2)
    json.dumps(report)
    overall = report["overall"]
    assert overall["fetches"] == 128 and overall["fetches_per_pixel"] == 2
    assert overall["requests"] == 2 and overall["lines_per_request"] == 4 and overall["sectors_per_request"] == 4
    assert overall["l1_hit_rate"] == 0.5  # first request misses its 4 lines, the second hits them
    assert overall["l2_hit_rate"] == 0.0
    assert overall["dram_bytes"] == 4 * 64 and overall["dram_bytes_per_pixel"] == 4.0
    assert overall["l2_bytes_per_pixel"] == 4.0
    assert overall["footprint_texels"] == 1.0 and overall["unique_lines_per_work_group"] == 4
    assert overall["l1"] == {"accesses": 8, "line_hit_rate": 0.5, "sectors_requested": 8, "sector_hit_rate": 0.5,
                             "fill_bytes": 64}
    assert overall["l2"]["accesses"] == 4 and overall["l2"]["line_hit_rate"] == 0.0
    hist = overall["reuse"]["histogram"]
    assert hist["cold"] == 4 and hist["bins"][-1]["hi"] >= 3  # each line again after the 3 others
    assert report["by_depth"][0]["depth_lo"] == 1.0 and report["by_depth"][1]["depth_hi"] == 10.0
    for b in report["by_depth"]:
        assert set(BIN_KEYS) <= set(b)
        assert b["pixels"] == 32 and b["fetches_per_pixel"] == 2 and b["l1_hit_rate"] == 0.5
        # every line is shared by 16 lanes, 8 of each half: 64 B / 16 lanes = 4 B per fetch that missed
        assert b["dram_bytes_per_pixel"] == 4.0 and b["lines_per_request"] == 4
        assert b["footprint_texels"] == 1.0 and b["unique_lines_per_work_group"] == 4


def test_report_sectors_and_shares():
    # the same trace on a sectored hierarchy: a 64 B line of 2 rows = two 32 B sectors (one per row)
    trace, depth = tiny_report_inputs()
    p = tiny_preset(l1=Cache(64, 64 * 16, 16, 32), l2=Cache(64, 64 * 64, 16, 32))
    overall = build_report(trace, depth, local_size=(8, 8), preset=p, depth_bins=2)["overall"]
    assert overall["lines_per_request"] == 4 and overall["sectors_per_request"] == 8
    assert overall["dram_bytes"] == 8 * 32 and overall["l2"]["sectors_requested"] == 8


def test_report_unbinned_pixels_count_only_overall():
    trace, depth = tiny_report_inputs()
    depth[0, :] = np.inf
    depth[1, 0] = np.nan
    depth[1, 1] = -1.0
    report = build_report(trace, depth, local_size=(8, 8), preset=tiny_preset(), depth_bins=3)
    bins = report["by_depth"]
    assert len(bins) == 3 and sum(b["pixels"] for b in bins) == 64 - 10
    assert report["overall"]["pixels"] == 64 and report["overall"]["valid_pixels"] == 54
    binned_fetches = sum(b["fetches_per_pixel"] * b["pixels"] for b in bins if b["pixels"])
    assert binned_fetches == 128 - 20
    assert bins[1]["pixels"] == 0 and bins[1]["l1_hit_rate"] is None
    empty = build_report(trace, np.full((8, 8), np.inf), local_size=(8, 8), preset=tiny_preset(), reuse=False)
    assert empty["by_depth"] == [] and empty["overall"]["fetches"] == 128 and empty["overall"]["reuse"] is None


@pytest.mark.parametrize("p", ["ga102", "hd3870", HIERARCHIES[3], HIERARCHIES[4]],
                         ids=["ga102", "hd3870", "private-l2", "sector16-to-line64"])
def test_report_sums_are_conserved(p):
    rng = np.random.default_rng(5)
    width, height = 40, 24
    trace = random_trace(rng, width, height, (8, 8), max_fetches=8, radius=10)
    depth = rng.uniform(0.5, 20.0, (height, width)).astype(np.float32)
    report = build_report(trace, depth, local_size=(8, 8), preset=p, depth_bins=4)
    overall, bins = report["overall"], report["by_depth"]
    if p == "ga102":
        assert report["preset"]["name"] == "ga102" and "mod 68" in report["issue_order"]
    assert sum(b["pixels"] for b in bins) == width * height
    total = sum(b["dram_bytes_per_pixel"] * b["pixels"] for b in bins)
    assert total == pytest.approx(overall["dram_bytes"])
    total = sum(b["l2_bytes_per_pixel"] * b["pixels"] for b in bins)
    assert total == pytest.approx(overall["bytes_from_l2"])
    assert sum(b["fetches_per_pixel"] * b["pixels"] for b in bins) == pytest.approx(trace.size)
    json.dumps(report)


def test_report_input_errors():
    trace, depth = tiny_report_inputs()
    with pytest.raises(ValueError, match="sorted"):
        build_report(trace[::-1], depth, local_size=(8, 8), preset=tiny_preset())
    bad = trace.copy()
    bad["x"][3] = 8
    with pytest.raises(ValueError, match="'x'"):
        build_report(bad, depth, local_size=(8, 8), preset=tiny_preset())
    with pytest.raises(ValueError, match="fields"):
        build_report(np.zeros(3), depth, local_size=(8, 8), preset=tiny_preset())
    with pytest.raises(ValueError, match="preset must be one of"):
        build_report(trace, depth, local_size=(8, 8), preset="gtx480")
    with pytest.raises(ValueError, match="global_size"):
        build_report(trace, depth, local_size=(8, 8), preset=tiny_preset(), global_size=(12, 8))
    with pytest.raises(ValueError, match="depth_bins"):
        build_report(trace, depth, local_size=(8, 8), preset=tiny_preset(), depth_bins=0)


def test_presets_are_valid_and_serialisable(tmp_path):
    for name in ("hd3870", "ga102", "h100", "rdna2", "host-cpu", "epyc-zen1", "golden-cove"):
        p = preset(name)
        assert p is PRESETS[name] and p.name == name
        json.dumps(p.describe())
        assert p.dram_fill_bytes == p.l2.fill_bytes
    assert preset("ga102").l1.sector_bytes == 32 and preset("h100").l2.capacity_bytes == 50 * 2**20
    assert preset("hd3870").l1_instances == 1 and preset("epyc-zen1").l2_instances == 2
    # sysfs figures are read when present, else the Zen 1 VM's are used
    root = tmp_path / "cache"
    for index, (level, kind, size, ways) in enumerate([(1, "Data", "48K", 12), (1, "Instruction", "32K", 8),
                                                       (2, "Unified", "2048K", 16)]):
        d = root / f"index{index}"
        d.mkdir(parents=True)
        for field, value in [("level", level), ("type", kind), ("size", size), ("ways_of_associativity", ways),
                             ("coherency_line_size", 64)]:
            (d / field).write_text(f"{value}\n")
    cpu = host_cpu(root)
    assert cpu.l1 == Cache(64, 48 * 1024, 12) and cpu.l2 == Cache(64, 2 * 2**20, 16)
    fallback = host_cpu(tmp_path / "missing")
    assert fallback.l1 == Cache(64, 32 * 1024, 8) and fallback.l2 == Cache(64, 512 * 1024, 8)
    with pytest.raises(ValueError, match="same line size"):
        tiny_preset(l2=Cache(128, 4096, 4))
    with pytest.raises(ValueError, match="wave_order"):
        tiny_preset(wave_order="random")


@pytest.mark.parametrize("engine", ["numpy", "auto"])
def test_footprints_measure_each_mip_level_in_its_own_texels(engine, monkeypatch):
    """A pixel reading texel (30, 20) on level 0 and (2, 1), (3, 1) on mip level 3 spans 1 + 2 texels, not the
    bounding box of coordinates of different textures; depth and normals share level 0's box."""
    from ibao_cl.profiler import _jit
    from ibao_cl.profiler.report import _footprints

    monkeypatch.setattr(_jit, "ENGINE", engine)
    rows = [(0, 0, 30, 20, 0), (0, 1, 30, 20, 1), (0, 2, 2, 1, 5), (0, 3, 3, 1, 5), (1, 0, 5, 5, 0), (1, 1, 7, 6, 0)]
    trace = np.array(rows, dtype=TRACE_DTYPE)
    area, items = _footprints(trace, np.array([0, 1]), 2)
    assert area.tolist() == [3.0, 6.0] and items.tolist() == [1, 1]
