"""The LRU cache core against a brute-force per-access reference (identical hits, access by access).

Every test runs on both engines: the NumPy one and, where numba is installed,
the compiled one (the numba loops beside the NumPy code, ``ibao_cl.profiler._jit``).  The last tests compare the
two engines array for array, on random line streams and on whole replays of
real kernel traces through every preset.
"""

import dataclasses
from collections import OrderedDict

import numpy as np
import pytest

import analytic
import ibao_cl
from ibao_cl.profiler import TRACE_DTYPE, Cache, _jit, issue, presets, report, simulate, simulate_detailed
from ibao_cl.profiler.cache import simulate_lines
from ibao_cl.profiler.trace import UNUSED, _decode_compiled, decode_trace, trace_kernel

ENGINES = ["numpy"] + (["compiled"] if _jit.AVAILABLE else [])


@pytest.fixture(params=ENGINES, autouse=True)
def engine(request, monkeypatch):
    """Run the test on one engine ("numpy", or "compiled" where numba is installed)."""
    monkeypatch.setattr(_jit, "ENGINE", "numpy" if request.param == "numpy" else "auto")
    assert _jit.enabled() == (request.param == "compiled")
    return request.param


def both_engines(function, monkeypatch):
    """``function()`` on the NumPy engine and on the compiled one."""
    out = []
    for name in ("numpy", "auto"):
        monkeypatch.setattr(_jit, "ENGINE", name)
        out.append(function())
    return out


def reference_lru(addresses, line_bytes, capacity_bytes, ways, sector_bytes=None):
    """Obviously correct: one OrderedDict per set (LRU first), each line holding its valid sectors."""
    sector_bytes = sector_bytes or line_bytes
    sets = capacity_bytes // line_bytes // ways
    state = [OrderedDict() for _ in range(sets)]
    line_hit, sector_hit = [], []
    for addr in addresses:
        line, sector = addr // line_bytes, (addr % line_bytes) // sector_bytes
        lru = state[line % sets]
        if line in lru:
            lru.move_to_end(line)
            line_hit.append(True)
            sector_hit.append(sector in lru[line])
            lru[line].add(sector)
        else:
            line_hit.append(False)
            sector_hit.append(False)
            if len(lru) == ways:
                lru.popitem(last=False)
            lru[line] = {sector}
    return np.array(line_hit, dtype=bool), np.array(sector_hit, dtype=bool)


GEOMETRIES = [
    # (line, sets, ways, sector)
    (64, 1, 1, None),     # a single line
    (64, 8, 1, None),     # direct mapped
    (32, 4, 2, None),
    (64, 3, 4, None),     # non-power-of-two set count (modulo indexing)
    (128, 1, 16, None),   # fully associative
    (128, 4, 4, 32),      # sectored like NVIDIA
    (64, 2, 3, 16),
    (128, 1, 8, 64),      # fully associative, two sectors
    (16, 5, 2, 4),
]


@pytest.mark.parametrize("line,sets,ways,sector", GEOMETRIES)
def test_random_traces_match_reference(line, sets, ways, sector):
    cache = Cache(line, line * sets * ways, ways, sector)
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 600))
        span = line * sets * ways * int(rng.integers(1, 4))
        if seed % 3 == 0:  # local walks: more reuse, more sector hits
            addr = np.abs(np.cumsum(rng.integers(-line, line + 1, n))) % span
        else:
            addr = rng.integers(0, span, n)
        got = simulate_detailed(addr, cache)
        want_line, want_sector = reference_lru(addr.tolist(), line, cache.capacity_bytes, ways, sector)
        np.testing.assert_array_equal(got.line_hit, want_line)
        np.testing.assert_array_equal(got.sector_hit, want_sector)
        np.testing.assert_array_equal(simulate(addr, cache), want_sector)


def test_stride_that_thrashes_one_set():
    cache = Cache(64, 64 * 8 * 4, 4)  # 8 sets, 4 ways
    stride = 64 * 8  # every address in set 0
    five = np.tile(np.arange(5) * stride, 20)
    assert not simulate(five, cache).any()  # 5 lines cycled through 4 ways: LRU always evicts the next one
    four = np.tile(np.arange(4) * stride, 20)
    hits = simulate(four, cache)
    assert not hits[:4].any() and hits[4:].all()
    # the same five lines spread over sets fit easily
    spread = np.tile(np.arange(5) * 64, 20)
    assert simulate(spread, cache)[5:].all()


@pytest.mark.parametrize("ways", [1, 4, 16])
def test_cyclic_sweep_capacity_and_one_more(ways):
    lines = 16
    cache = Cache(32, 32 * lines, ways)  # lines/ways sets
    fits = np.tile(np.arange(lines) * 32, 5)
    hits = simulate(fits, cache)
    assert not hits[:lines].any() and hits[lines:].all()
    if ways == lines:  # fully associative LRU: one line too many and a cyclic sweep never hits
        assert not simulate(np.tile(np.arange(lines + 1) * 32, 5), cache).any()


def test_sector_miss_in_present_line():
    cache = Cache(128, 128 * 4, 4, 32)
    result = simulate_detailed([0, 32, 4, 36, 96], cache)
    np.testing.assert_array_equal(result.line_hit, [False, True, True, True, True])
    np.testing.assert_array_equal(result.sector_hit, [False, False, True, True, False])
    # a re-allocated line starts with only the requested sector valid
    thrash = Cache(128, 128, 1, 32)
    result = simulate_detailed([0, 32, 128, 0, 32], thrash)
    np.testing.assert_array_equal(result.line_hit, [False, True, False, False, True])
    np.testing.assert_array_equal(result.sector_hit, [False, False, False, False, False])


def test_masks_and_instances():
    cache = Cache(128, 128 * 2, 2, 32)
    # two instances (set 0 and set 1 stand for two caches of one set each): no interference
    set_index = np.array([0, 1, 0, 1, 0, 1])
    line = np.array([7, 7, 8, 8, 7, 7])
    mask = np.array([0b0011, 0b0001, 0b1, 0b1, 0b0110, 0b0001], dtype=np.uint64)
    hit, missed = simulate_lines(set_index, line, mask, cache)
    np.testing.assert_array_equal(hit, [False, False, False, False, True, True])
    np.testing.assert_array_equal(missed, [0b0011, 0b0001, 0b1, 0b1, 0b0100, 0])


def test_empty_and_shapes():
    cache = Cache(64, 4096, 4)
    assert simulate([], cache).shape == (0,)
    assert simulate(np.array([5], dtype=np.uint32), cache).tolist() == [False]
    assert cache.sets == 16 and cache.lines == 64 and cache.fill_bytes == 64
    assert Cache(128, 4096, 4, 32).sectors_per_line == 4
    assert Cache(64, 4096, 4, 64).sector_bytes is None  # one sector = unsectored


@pytest.mark.parametrize("args,match", [
    ((48, 4096, 4), "line_bytes"),
    ((64, 4000, 4), "capacity_bytes"),
    ((64, 256, 8), "ways"),
    ((64, 64 * 12, 8), "multiple of ways"),
    ((64, 4096, 0), "ways"),
    ((64, 4096, 4, 24), "sector_bytes"),
    ((64, 4096, 4, 128), "sector_bytes"),
])
def test_invalid_geometry(args, match):
    with pytest.raises(ValueError, match=match):
        Cache(*args)


def test_invalid_addresses():
    cache = Cache(64, 4096, 4)
    with pytest.raises(ValueError, match="byte_addresses"):
        simulate([-1, 3], cache)
    with pytest.raises(TypeError, match="byte_addresses"):
        simulate([1.5], cache)
    with pytest.raises(TypeError, match="cache"):
        simulate([1], "L1")


needs_numba = pytest.mark.skipif(not _jit.AVAILABLE, reason="the compiled engine needs numba (bench extra)")


@_jit.jit(inline=True)
def _inlined_square(x):
    return x * x


@_jit.jit
def _called_sum(values):
    total = 0
    for v in values:
        total += _inlined_square(v)
    return total


@_jit.jit
def _sum_twice(values):
    return _called_sum(values) + _called_sum(values[::-1])


@needs_numba
def test_jit_loops_compile_with_the_loops_they_call():
    """A jit loop calling jit loops (one inlined) compiles in numba's nopython mode; the module keeps its names."""
    assert _sum_twice(np.arange(5)) == 60
    assert _sum_twice.compiled().nopython_signatures  # compiled or loaded from numba's cache
    assert isinstance(_called_sum, _jit.Loop) and isinstance(globals()["_inlined_square"], _jit.Loop)


@needs_numba
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
@pytest.mark.parametrize("ways,sets,sector_bits", [(1, 7, 1), (2, 16, 1), (4, 64, 4), (8, 5, 2), (12, 8, 1),
                                                   (16, 3, 4), (24, 2, 1), (64, 1, 8), (65, 1, 1), (256, 2, 2)])
def test_engines_agree_on_line_streams(engine, monkeypatch, ways, sets, sector_bits):
    """simulate_lines: identical hits and missed sectors, every width of set (4, 8, 16, 64 slots; > 64: NumPy)."""
    cache = Cache(64 * sector_bits, 64 * sector_bits * sets * ways, ways, 64 if sector_bits > 1 else None)
    for seed in range(6):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 20_000))
        instances = int(rng.integers(1, 4))
        span = sets * ways * int(rng.integers(1, 5))
        line = (np.abs(np.cumsum(rng.integers(-3, 4, n))) % span if seed % 2 else rng.integers(0, span, n))
        instance = rng.integers(0, instances, n)
        set_index = instance * sets + line % sets
        if seed == 5:  # sparse set numbers (numbered densely by the compiled engine)
            set_index = set_index * 1_000_003
        mask = rng.integers(1, 1 << sector_bits, n).astype(np.uint64)
        (hit_a, missed_a), (hit_b, missed_b) = both_engines(lambda: simulate_lines(set_index, line, mask, cache),
                                                            monkeypatch)
        np.testing.assert_array_equal(hit_a, hit_b)
        np.testing.assert_array_equal(missed_a, missed_b)
        assert hit_a.dtype == hit_b.dtype and missed_a.dtype == missed_b.dtype


def _traces():
    """Traces of real kernels on two analytic views (partial work-groups), and a cut one (no texel table).

    One replays as if its depth texels were IBAO's 8-byte surfels (texel sizes differ between buffers).
    """
    camera = ibao_cl.Camera.from_fov(75, 41, 60.0)
    out = []
    for scene in (analytic.sphere_on_plane(camera, tilt=10.0), analytic.crease(camera, tilt=20.0)):
        depth, normals = scene.float32()
        for kernel, keywords in (("ssao-raw", {}), ("hbao-raw", {}), ("bilateral", {"normal_power": 2})):
            run = trace_kernel(kernel, depth, camera, normals=normals, radius=0.8, samples=12, **keywords)
            out.append((kernel, depth, run))
    kernel, depth, run = out[0]
    out.append(("ssao-raw, 8-byte depth", depth, dataclasses.replace(run, texel_bytes=(8, 4, 4))))
    cut = run.trace[run.trace["item"] < run.global_size[0] * 6]  # six rows: fewer fetches than texels
    out.append(("ssao-raw rows", depth, dataclasses.replace(run, trace=cut)))
    return out


@needs_numba
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
@pytest.mark.parametrize("preset", sorted(presets.PRESETS))
def test_engines_agree_on_real_replays(engine, monkeypatch, preset):
    """A whole replay (issue order, coalescing, L1, L2, DRAM attribution): every array identical."""
    for name, depth, run in _traces():
        labels = np.random.default_rng(0).integers(0, 5, run.global_size[0] * run.global_size[1])
        replays = both_engines(lambda: issue.replay(run.trace, width=depth.shape[1], height=depth.shape[0],
                                                     local_size=run.local_size, global_size=run.global_size,
                                                     preset=preset, item_labels=labels, n_labels=5,
                                                     texel_bytes=run.texel_bytes), monkeypatch)
        for field in issue.Replay.__dataclass_fields__:
            a, b = (getattr(r, field) for r in replays)
            if field == "address_map":
                assert a == b
                continue
            assert a.dtype == b.dtype, (name, field)
            np.testing.assert_array_equal(a, b, err_msg=f"{name} {preset} {field}")


@needs_numba
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
def test_engines_agree_on_a_random_trace(engine, monkeypatch):
    """Random fetches (all three buffers, scattered): the compiled issue keys and coalescing match NumPy's."""
    rng = np.random.default_rng(9)
    geo = issue.make_geometry(40, 24, (8, 4))
    rows = []
    for item in range(geo.items):
        count = int(rng.integers(0, 30))
        rows += [(item, k, int(rng.integers(0, 40)), int(rng.integers(0, 24)), int(rng.integers(0, 3)))
                 for k in range(count)]
    trace = np.array(rows, dtype=ibao_cl.profiler.TRACE_DTYPE)
    for preset in ("hd3870", "ga102", "rdna2"):
        replays = both_engines(lambda: issue.replay(trace, width=40, height=24, local_size=(8, 4), preset=preset),
                               monkeypatch)
        for field in issue.Replay.__dataclass_fields__:
            if field != "address_map":
                np.testing.assert_array_equal(getattr(replays[0], field), getattr(replays[1], field))


def test_trace_checks_say_the_same_on_both_engines(engine):
    """check_trace: the compiled one-pass summary refuses what the NumPy checks refuse, with the same words."""
    geo = issue.make_geometry(16, 8, (8, 4))
    rows = [(item, k, item % 16, item // 16, k % 3) for item in range(geo.items) for k in range(3)]
    good = np.array(rows, dtype=ibao_cl.profiler.TRACE_DTYPE)
    assert issue.check_trace(good, geo) is not None
    cases = []
    swapped = good.copy()
    swapped[[4, 5]] = swapped[[5, 4]]
    repeated = good.copy()
    repeated["fetch"][1] = 0
    cases += [(swapped, "sorted"), (repeated, "sorted")]
    for field, value, words in (("x", 16, "'x' must lie in"), ("y", -1, "'y' must lie in"),
                                ("item", geo.items, "'item' must lie in"), ("fetch", -2, "'fetch' must be >= 0"),
                                ("buffer", 10, "'buffer' must be 0")):  # 3..9: IBAO's mip levels
        bad = good.copy()
        bad[field][7] = value
        cases.append((bad, words))
    for bad, words in cases:
        with pytest.raises(ValueError, match=words):
            issue.check_trace(bad, geo)


# ---- trace decoding and report sums: the compiled passes against the NumPy code --------------------------------


def _encode(trace, items, stride):
    """The raw trace buffer that decodes to ``trace`` (kernels/common.h: x | y << 15 | buffer << 28)."""
    slots = np.full(items * stride, UNUSED, dtype=np.uint32)
    words = trace["x"].astype(np.uint32) | trace["y"].astype(np.uint32) << 15 | trace["buffer"].astype(np.uint32) << 28
    slots[trace["item"].astype(np.int64) * stride + trace["fetch"]] = words
    return slots


def _real_runs():
    """A small traced ssao-raw frame and a traced ibao frame (partial work-groups)."""
    camera = ibao_cl.Camera.from_fov(75, 41, 60.0)
    depth, normals = analytic.sphere_on_plane(camera, tilt=10.0).float32()
    return [(kernel, depth, trace_kernel(kernel, depth, camera, normals=normals, radius=0.8, samples=12))
            for kernel in ("ssao-raw", "ibao")]


def _assert_same_arrays(got, want, what):
    for name in want.dtype.names or ():
        _assert_same_arrays(got[name], want[name], f"{what} {name}")
    assert got.dtype == want.dtype and got.shape == want.shape, what
    np.testing.assert_array_equal(got, want, err_msg=what)


@needs_numba
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
def test_engines_agree_on_decoding(engine, monkeypatch):
    """decode_trace: the compiled two-pass decoding gives NumPy's rows, field for field, and refuses what it refuses."""
    rng = np.random.default_rng(4)
    words = rng.integers(0, UNUSED, 6000, dtype=np.uint32)  # every bit pattern but UNUSED, buffer bits 0-3 included
    sparse = np.where(rng.random(6000) < 0.3, words, UNUSED)  # mostly unused slots
    one = np.full(6 * 5, UNUSED, dtype=np.uint32)
    one[13] = 7 | 9 << 15 | 2 << 28  # a single fetch: item 2, fetch 3 (kernels/common.h, TEXEL_WORD)
    cases = [("empty", np.zeros(0, np.uint32), 4), ("all unused", np.full(40, UNUSED, np.uint32), 8),
             ("one fetch", one, 5), ("all used", words, 12), ("sparse", sparse, 12), ("stride 1", sparse, 1),
             ("one item", sparse, sparse.size)]
    for name, depth, run in _real_runs():
        stride = int(run.trace["fetch"].max()) + 3  # unused slots after each item's last fetch
        cases.append((name, _encode(run.trace, run.global_size[0] * run.global_size[1], stride), stride))
        monkeypatch.setattr(_jit, "ENGINE", "numpy")
        _assert_same_arrays(decode_trace(cases[-1][1], stride), run.trace, f"{name} round trip")
    for name, slots, stride in cases:
        want, via_engine = both_engines(lambda: decode_trace(slots, stride), monkeypatch)
        _assert_same_arrays(_decode_compiled(slots, stride), want, name)
        _assert_same_arrays(via_engine, want, f"{name} (engine)")
    assert decode_trace(one, 5).tolist() == [(2, 3, 7, 9, 2)]
    for name in ("numpy", "auto"):
        monkeypatch.setattr(_jit, "ENGINE", name)
        with pytest.raises(ValueError):
            decode_trace(np.zeros(10, np.uint32), 4)


def _random_trace(rng, geo, max_fetches, width, height):
    rows = [(item, k, int(rng.integers(0, width)), int(rng.integers(0, height)), int(rng.integers(0, 3)))
            for item in range(geo.items) for k in sorted(rng.choice(40, int(rng.integers(0, max_fetches + 1)),
                                                                     replace=False))]
    return np.array(rows, dtype=TRACE_DTYPE).reshape(-1)


def _report_cases():
    """(name, trace, depth, geometry, labels, n_labels): real frames and random traces with edge cases."""
    out = []
    for name, depth, run in _real_runs():
        geo = issue.make_geometry(depth.shape[1], depth.shape[0], run.local_size, run.global_size)
        labels = np.random.default_rng(0).integers(0, 5, geo.items)
        out += [(name, run.trace, depth, geo, labels, 5),
                (f"{name}, one label", run.trace, depth, geo, np.full(geo.items, 3), 5)]
    rng = np.random.default_rng(11)
    width, height = 40, 24
    geo = issue.make_geometry(width, height, (8, 4))
    depth = rng.uniform(0.5, 20.0, (height, width)).astype(np.float32)
    trace = _random_trace(rng, geo, 12, width, height)
    single = np.array([(37, 5, 3, 4, 1)], dtype=TRACE_DTYPE)
    out += [("random", trace, depth, geo, rng.integers(0, 4, geo.items), 4),
            ("random, one label", trace, depth, geo, np.full(geo.items, 6), 7),
            ("random, few items", _random_trace(rng, geo, 1, width, height), depth, geo,
             rng.integers(0, 3, geo.items), 3),
            ("one fetch", single, depth, geo, np.ones(geo.items, np.int64), 2),
            ("empty", single[:0], depth, geo, np.zeros(geo.items, np.int64), 2)]
    return out


@needs_numba
@pytest.mark.parametrize("engine", ["compiled"], indirect=True)
@pytest.mark.parametrize("preset", ["hd3870", "ga102", "rdna2"])
def test_engines_agree_on_report_sums(engine, monkeypatch, preset):
    """_label_sums, _unique_lines_per_group, _footprints and the whole report: the compiled passes give the same
    numbers, float sums included (the same terms added in the same order), called directly and through the engine."""
    p = presets.preset(preset)
    for name, trace, depth, geo, labels, n_labels in _report_cases():
        what = f"{name} {preset}"
        arr = issue.check_trace(trace, geo)
        monkeypatch.setattr(_jit, "ENGINE", "numpy")
        kernel = ibao_cl.methods.KERNELS.get(name.split(",")[0])  # a real run: its kernel's texels (IBAO's mip levels)
        texel_bytes = kernel.texels(kernel.check({})) if kernel is not None else (4, 4, 4)
        rp = issue.replay_checked(arr, geo, p, labels, n_labels, texel_bytes)
        want_lines = report._unique_lines_per_group(rp, geo.groups)
        want_sums = report._label_sums(rp, n_labels, geo.groups)
        want_foot = report._footprints(arr, labels, n_labels)
        lines = report._unique_lines_compiled(rp.req_group, rp.req_lines, rp.acc_line, geo.groups)
        _assert_same_arrays(lines, want_lines, f"{what} unique lines")
        sums = report._label_sums_compiled(rp, n_labels, lines) if trace.size else want_sums  # (empty: report's own zeros)
        assert sums.keys() == want_sums.keys()
        for key, value in want_sums.items():
            _assert_same_arrays(sums[key], value, f"{what} {key}")
        for got, want in zip(report._footprints_compiled(arr, labels, n_labels), want_foot):
            _assert_same_arrays(got, want, f"{what} footprints")
        if name.startswith("random") or name.endswith("label"):
            continue
        reports = both_engines(lambda: report.build_report(trace, depth, local_size=(geo.local_x, geo.local_y),
                                                           preset=p, global_size=(geo.global_x, geo.global_y),
                                                           texel_bytes=texel_bytes),
                               monkeypatch)
        assert reports[0] == reports[1], what
    assert report._unique_lines_compiled(np.zeros(2, np.int64), np.ones(2, np.int32),
                                           np.array([0, 10**9]), 1) is None  # too sparse for a table of lines
