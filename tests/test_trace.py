"""Traced kernels: exact fetch traces, inside the image, and the same AO bit for bit.

The trace each kernel writes under IBAO_TRACE is compared, row for row, with
the fetches its NumPy twin says the method performs (tests/twins.py), on
analytic scenes and random depth maps: the trace doubles as an
out-of-bounds-read detector and as a check of the fetch count the method
promises.  A row's fetch index is its slot, the fetch instruction: the
twins record one fetch site per instruction in program order, and site k
must be slot k (so slot 2 + k of IBAO holds sample k's texel as NumPy
computes it).  Independently of the TRACE_FETCH_AT calls, an
IBAO_RECORD_LOADS build has the load macros record every global load a
work-item executes; that record must be the trace, load for load, in slot
order.
"""

import numpy as np
import pytest

import ibao_cl
import twins
import twins_horizon
from ibao_cl.bilateral import spatial_weights
from ibao_cl.ibao import IBAOParams, disk_pattern
from ibao_cl.profiler.trace import trace_kernel
from ibao_cl.ssao import SSAOParams, hemisphere_kernel, rotation_tile
from twin_scenes import TRACE_ORTHOGRAPHIC as ORTHO
from twin_scenes import TRACE_PERSPECTIVE as CAMERA
from twin_scenes import TRACE_SCENES as SCENES
from twin_scenes import trace_inputs


def _check(run, record, camera):
    twins.assert_trace(run.trace, twins_horizon.expected_slot_trace(record, run.global_size), camera)


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("camera", [CAMERA, ORTHO], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
def test_ssao_trace(scene, camera, local_size):
    depth, normals, packed = trace_inputs(scene, camera)
    run = trace_kernel("ssao-raw", depth, camera, normals=normals, local_size=local_size, radius=1.0, samples=12, seed=3)
    record = []
    params = SSAOParams.check(radius=1.0, samples=12, seed=3)  # the library's defaults otherwise
    twin = twins.ssao(depth, camera, packed, hemisphere_kernel(12, 3), rotation_tile(4, 3), radius=1.0,
                      bias=params.bias, intensity=params.intensity, tile=4, record=record)
    _check(run, record, camera)
    assert np.array_equal(run.output, twin)
    assert np.array_equal(run.output, ibao_cl.ssao(depth, camera, normals=normals, samples=12, seed=3, blur=False))


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("camera", [CAMERA, ORTHO], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("max_px,mip_levels", [(9.0, 0), (2.0, 3), (1.0, 7)])
def test_ibao_trace(scene, camera, max_px, mip_levels):
    """Slot 2 + k is sample k's texel at its level: buffer 0 at level 0, buffer 2 + m at mip level m."""
    depth, normals, packed = trace_inputs(scene, camera)
    keywords = dict(radius=1.2, samples=10, max_radius_px=max_px, mip_levels=mip_levels)
    run = trace_kernel("ibao", depth, camera, normals=normals, **keywords)
    record = []
    params = IBAOParams.check(**keywords)
    twin = twins.ibao(depth, camera, packed, disk_pattern(10), radius=1.2, max_radius_px=max_px, bias=params.bias,
                      strength=params.strength, record=record,
                      filtered=False, mip_levels=mip_levels)
    _check(run, record, camera)
    if mip_levels:
        assert np.any(run.trace["buffer"] >= 3), "some samples read the mip chain"
    assert np.array_equal(run.output, twin)  # the sampling pass's own output, before the de-interleaving passes
    untraced = ibao_cl.ibao(depth, camera, normals=normals, **keywords)  # this pass, then the de-interleaving passes
    assert np.array_equal(twins.ibao_deinterleave(run.output, np.asarray(depth, np.float32)), untraced)


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("radius,normal_power", [(2, 0), (1, 3)])
def test_bilateral_trace(scene, radius, normal_power):
    depth, normals, packed = trace_inputs(scene, CAMERA)
    noisy = np.random.default_rng(4).uniform(0, 1, depth.shape).astype(np.float32)
    run = trace_kernel("bilateral", depth, CAMERA, normals=normals, ao=noisy, blur_radius=radius,
                       normal_power=normal_power, radius=0.7, samples=8)  # the AO radius does not apply
    record = []
    twin = twins.bilateral(noisy, depth, spatial_weights(radius, float(radius)), radius=radius,
                           depth_tolerance=0.1, packed=packed, normal_power=normal_power, record=record)
    _check(run, record, CAMERA)
    assert np.array_equal(run.output, twin)


@pytest.mark.parametrize("scene", SCENES)
def test_prepass_traces(scene):
    depth, normals, packed = trace_inputs(scene, CAMERA)
    record = []
    twins.reconstruct_normals(depth, CAMERA, record=record)
    run = trace_kernel("normals", depth, CAMERA)
    _check(run, record, CAMERA)
    assert np.array_equal(run.output, twins.reconstruct_normals(depth, CAMERA))
    record = []
    surfel_depth, surfel_area = twins.ibao_surfels(depth, CAMERA, packed, record=record)
    run = trace_kernel("ibao-surfels", depth, CAMERA, normals=normals, surfel_format="float")
    _check(run, record, CAMERA)
    assert np.array_equal(run.output["depth"], surfel_depth) and np.array_equal(run.output["area"], surfel_area)


@pytest.mark.parametrize("scene", SCENES)
def test_packed_surfel_prepass_is_the_twins_words(scene):
    """Packed surfels: the same fetches, and words whose decoded depth and area are the twin's bits (the
    decoding is one-to-one on surfaces, and both are 0 elsewhere)."""
    depth, normals, packed = trace_inputs(scene, CAMERA)
    record = []
    want = twins.ibao_surfels(depth, CAMERA, packed, record=record, surfel_format="packed")
    run = trace_kernel("ibao-surfels", depth, CAMERA, normals=normals, surfel_format="packed")
    _check(run, record, CAMERA)
    assert run.output.dtype == np.uint32
    for got, expected in zip(twins.unpack_surfels(run.output), want):
        assert np.array_equal(got, expected)


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("surfel_format", ["float", "packed"])
def test_mip_pass_trace(scene, surfel_format):
    """ibao-mip: each level-1 texel reads its four children of level 0 (fewer on the odd last row and
    column); its output is level 1, the twin's bits (packed: its words decoded)."""
    depth, normals, packed = trace_inputs(scene, CAMERA)
    run = trace_kernel("ibao-mip", depth, CAMERA, normals=normals, mip_levels=1, surfel_format=surfel_format)
    record = []
    level_0 = twins.ibao_surfels(depth, CAMERA, packed, surfel_format=surfel_format)
    chain = twins.ibao_surfel_mip(*level_0, 1, record=record, surfel_format=surfel_format)
    _check(run, record, CAMERA)
    h, w = chain[1][0].shape
    assert (h, w) == (-(-CAMERA.height // 2), -(-CAMERA.width // 2))
    got = (run.output["depth"], run.output["area"]) if surfel_format == "float" else twins.unpack_surfels(run.output)
    assert np.array_equal(got[0][:h, :w], chain[1][0])
    assert np.array_equal(got[1][:h, :w], chain[1][1])


def test_mip_pass_needs_a_chain():
    depth, normals, _ = trace_inputs("sphere", CAMERA)
    with pytest.raises(ibao_cl.InputError, match="mip_levels >= 1"):
        trace_kernel("ibao-mip", depth, CAMERA, normals=normals, mip_levels=0)


@pytest.mark.parametrize("scene", SCENES)
def test_local_tile_with_the_mip_chain_is_the_same_ao(scene):
    """The tile holds level 0; samples on coarser levels read global memory, at slots after the tile's."""
    depth, normals, packed = trace_inputs(scene, CAMERA)
    params = dict(radius=1.2, samples=10, max_radius_px=2.0, mip_levels=3)
    tiled = trace_kernel("ibao-tiled", depth, CAMERA, normals=normals, **params)
    plain = trace_kernel("ibao", depth, CAMERA, normals=normals, **params)
    assert np.array_equal(tiled.output, plain.output)
    coarse = tiled.trace[tiled.trace["buffer"] >= 3]
    plain_coarse = plain.trace[plain.trace["buffer"] >= 3]
    assert coarse.size == plain_coarse.size > 0  # the same coarse fetches, and only level 0 from the tile
    assert np.all(tiled.trace[tiled.trace["buffer"] < 3]["buffer"] == np.where(
        tiled.trace[tiled.trace["buffer"] < 3]["fetch"] == 1, 1, 0))


def test_a_trace_larger_than_its_words_can_name_is_refused():
    from ibao_cl.profiler.trace import MAX_TRACED_HEIGHT

    camera = ibao_cl.Camera.from_fov(4, MAX_TRACED_HEIGHT + 1, 60.0)
    with pytest.raises(ibao_cl.InputError, match="a traced image is at most"):
        trace_kernel("ibao", np.ones((MAX_TRACED_HEIGHT + 1, 4), np.float32), camera)


def test_fetch_counts_are_the_promised_ones():
    """Empty pixels fetch their depth only; SSAO fetches at most 2 + N, IBAO ("solid") 2 + N."""
    depth, normals, _ = trace_inputs("random-1", CAMERA)
    empty = ~np.isfinite(depth)
    for kernel in ("ssao-raw", "ibao"):
        run = trace_kernel(kernel, depth, CAMERA, normals=normals, samples=12)
        counts = np.bincount(run.trace["item"], minlength=run.global_size[0] * run.global_size[1])
        counts = counts.reshape(run.global_size[1], run.global_size[0])[: CAMERA.height, : CAMERA.width]
        assert np.all(counts[empty] == 1)
        assert np.all((counts[~empty] >= 2) & (counts[~empty] <= 2 + 12))


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
def test_ibao_local_tile_is_the_same_ao_and_traces_its_tile(scene, local_size):
    """The GPU variant reads its samples from a local-memory tile: same bits; its global reads are the tile's."""
    depth, normals, packed = trace_inputs(scene, CAMERA)
    params = dict(radius=1.2, samples=10, max_radius_px=5.0, mip_levels=0)
    run = trace_kernel("ibao-tiled", depth, CAMERA, normals=normals, local_size=local_size, **params)
    plain = trace_kernel("ibao", depth, CAMERA, normals=normals, local_size=local_size, **params)
    assert np.array_equal(run.output, plain.output)
    # Expected fetches: the pixel's own surfel and normal, then its share of the tile, row by row, at the slot
    # of the n-th texel it copies (work-items outside the image copy their share too).
    apron = 6  # ceil(max_radius_px) + 1
    (lx, ly), (gx, gy) = local_size, run.global_size
    tile_w, tile_h = lx + 2 * apron, ly + 2 * apron
    rows = []
    for y in range(gy):
        for x in range(gx):
            live = x < CAMERA.width and y < CAMERA.height
            fetches = []  # (slot, x, y, buffer)
            if live:
                fetches.append((0, x, y, 0))
                if np.isfinite(depth[y, x]):
                    fetches.append((1, x, y, 1))
            x0, y0 = (x // lx) * lx - apron, (y // ly) * ly - apron
            for n, t in enumerate(range((y % ly) * lx + x % lx, tile_w * tile_h, lx * ly)):
                tx, ty = x0 + t % tile_w, y0 + t // tile_w
                if 0 <= tx < CAMERA.width and 0 <= ty < CAMERA.height:
                    fetches.append((2 + n, tx, ty, 0))
            rows += [(y * gx + x, k, fx, fy, b) for k, fx, fy, b in fetches]
    expected = np.array(rows, dtype=run.trace.dtype)
    for field in ("item", "fetch", "x", "y", "buffer"):
        assert np.array_equal(run.trace[field], expected[field]), field


class _FakeGPUFrame:
    """What tile_apron() looks at: a frame on a GPU with 48 KiB of local memory."""

    class runtime:  # noqa: N801 - a stand-in for Runtime
        is_cpu = False

        class info:  # noqa: N801
            local_mem_bytes = 48 * 1024

    class shape:  # noqa: N801
        width, height = 1280, 720

    def lanes(self, kernel):
        return 1

    def ndrange(self, kernel):
        return (1280, 720), (16, 8)


@pytest.mark.parametrize("max_radius_px,samples,surfel_format,expected", [  # (without the mip chain)
    (4.0, 16, "float", 5),      # 26 x 18 texels for 128 pixels x 16 samples: fewer reads, 3.7 KiB
    (4.0, 1, "float", 0),       # more tile texels than sample fetches
    (32.0, 64, "float", 0),     # 82 x 74 texels of 8 bytes: beyond 75 % of 48 KiB
    (24.0, 64, "float", 25),    # 66 x 58 x 8 bytes = 29.9 KiB, 0.47 reads per sample fetch
    (32.0, 64, "packed", 33),   # 82 x 74 x 4 bytes = 23.7 KiB: fits, 0.74 reads per sample fetch
    (48.0, 64, "packed", 0),    # 114 x 106 x 4 bytes = 47.2 KiB: beyond 75 % of 48 KiB
])
def test_gpus_take_the_local_tile_where_it_fits_and_saves_reads(max_radius_px, samples, surfel_format, expected):
    from ibao_cl.ibao import tile_apron

    params = IBAOParams.check(max_radius_px=max_radius_px, samples=samples, mip_levels=0, surfel_format=surfel_format)
    assert tile_apron(_FakeGPUFrame(), params) == expected


def test_a_forced_local_tile_too_large_for_local_memory_is_a_resource_error():
    """(On PoCL an oversized __local array is not refused: it overwrote memory and crashed the process.)"""
    from ibao_cl.errors import ResourceError
    from ibao_cl.ibao import tile_apron

    # apron 65: (16 + 130) x (8 + 130) texels of 8 bytes = 161,184 bytes against 49,152 (of 4: 80,592)
    with pytest.raises(ResourceError, match=r"146x138 texels of 8 bytes \(161184 bytes\).*49152 bytes"):
        tile_apron(_FakeGPUFrame(), IBAOParams.check(max_radius_px=64.0, surfel_format="float"), tile=True)
    with pytest.raises(ResourceError, match=r"146x138 texels of 4 bytes \(80592 bytes\).*49152 bytes"):
        tile_apron(_FakeGPUFrame(), IBAOParams.check(max_radius_px=64.0), tile=True)
    assert tile_apron(_FakeGPUFrame(), IBAOParams.check(max_radius_px=16.0), tile=True) == 17


def test_a_local_tile_wider_than_the_image_is_the_image_same_bits():
    """The apron never exceeds the image's larger side (the whole image is then in every tile)."""
    depth, normals, _ = trace_inputs("sphere", CAMERA)
    params = dict(radius=40.0, samples=10, max_radius_px=500.0)  # regions far wider than the 37 x 23 view
    tiled = trace_kernel("ibao-tiled", depth, CAMERA, normals=normals, local_size=(8, 8), **params)
    plain = trace_kernel("ibao", depth, CAMERA, normals=normals, local_size=(8, 8), **params)
    assert np.array_equal(tiled.output, plain.output)
    texels_per_item = -(-(8 + 2 * CAMERA.width) ** 2 // 64)  # apron = 37, the larger side (not 501)
    assert tiled.trace["fetch"].max() <= 1 + texels_per_item


def test_cpus_never_take_the_local_tile():
    from ibao_cl.frame import upload_frame
    from ibao_cl.ibao import tile_apron

    depth, normals, _ = trace_inputs("sphere", CAMERA)
    for lanes in (None, 1):
        frame = upload_frame(depth, CAMERA, normals, lanes=lanes)
        assert tile_apron(frame, IBAOParams.check(max_radius_px=2.0, samples=64)) == 0


# ---- the load record: every global load the kernels execute is the trace -------------------------------

#: 320 x 180 with 8 x 8 work-groups: rows 180-183 are padding work-items, which must load nothing.
WIDE = ibao_cl.Camera.from_fov(320, 180, 60.0)


def _holes(camera, seed):
    """Random depth with every kind of hole (inf, NaN, 0, negative) and random normals."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 6.0, camera.shape)
    for hole, share in ((np.inf, 0.1), (np.nan, 0.05), (0.0, 0.05), (-1.0, 0.05)):
        depth[rng.random(camera.shape) < share] = hole
    return depth.astype(np.float32), rng.normal(size=camera.shape + (3,)).astype(np.float32)


#: Every traced kernel of the registry, with settings that exercise each of its loads.
RECORDED = [
    pytest.param("normals", {}, id="normals"),
    pytest.param("ssao-raw", dict(samples=12, radius=1.0), id="ssao-raw"),
    pytest.param("bilateral", dict(blur_radius=2), id="bilateral"),
    pytest.param("bilateral", dict(blur_radius=1, normal_power=2), id="bilateral-normals"),
    pytest.param("hbao-raw", dict(samples=12, radius=1.0), id="hbao-raw"),
    pytest.param("gtao-raw", dict(samples=12, radius=1.0), id="gtao-raw"),
    pytest.param("vbao-raw", dict(samples=12, radius=1.0), id="vbao-raw"),
    pytest.param("ibao-surfels", {}, id="ibao-surfels"),
    pytest.param("ibao", dict(samples=10, radius=1.2, max_radius_px=9.0), id="ibao"),
    pytest.param("ibao", dict(samples=10, radius=1.2, max_radius_px=9.0, mip_levels=0), id="ibao-no-chain"),
    pytest.param("ibao", dict(samples=10, radius=1.2, max_radius_px=2.0, mip_levels=4), id="ibao-mip"),
    pytest.param("ibao-mip", dict(mip_levels=2), id="ibao-mip-pass"),
    pytest.param("ibao", dict(samples=10, radius=1.2, max_radius_px=2.0, mip_levels=4, surfel_format="packed"),
                 id="ibao-packed"),
    pytest.param("ibao-mip", dict(mip_levels=2, surfel_format="packed"), id="ibao-mip-pass-packed"),
    pytest.param("ibao-tiled", dict(samples=10, radius=1.2, max_radius_px=5.0, surfel_format="packed"),
                 id="ibao-tiled-packed"),
    pytest.param("ibao-tiled", dict(samples=10, radius=1.2, max_radius_px=5.0), id="ibao-tiled"),
    pytest.param("ibao-tiled", dict(samples=10, radius=1.2, max_radius_px=5.0, mip_levels=0), id="ibao-tiled-no-chain"),
    pytest.param("ibao-deinterleave-rows", {}, id="ibao-deinterleave-rows"),
    pytest.param("ibao-deinterleave-columns", {}, id="ibao-deinterleave-columns"),
]


def _assert_loads_are_the_trace(run):
    """Per work-item, the recorded loads in execution order are the trace's fetches in slot order."""
    trace, loads = run.trace, run.loads
    assert trace.size == loads.size, "as many loads as traced fetches"
    for field in ("item", "x", "y", "buffer"):
        assert np.array_equal(trace[field], loads[field]), field


@pytest.mark.parametrize("kernel,params", RECORDED)
@pytest.mark.parametrize("camera", [WIDE, CAMERA], ids=["320x180", "37x23"])
def test_load_record_is_the_trace(kernel, params, camera):
    """Holes of every kind, samples outside the image, padding rows and columns: nothing loads that is not traced."""
    depth, normals = _holes(camera, 5)
    run = trace_kernel(kernel, depth, camera, normals=normals, record_loads=True, **params)
    _assert_loads_are_the_trace(run)
    gx, gy = run.global_size
    x, y = run.trace["item"] % gx, run.trace["item"] // gx
    if kernel == "ibao-mip":  # its work-items are level-1 texels, each reading its children
        assert np.all((x < -(-camera.width // 2)) & (y < -(-camera.height // 2))), "a work-item beyond level 1 loaded"
    elif kernel != "ibao-tiled":  # the tile's loads are the work-group's, padding work-items included
        assert np.all((x < camera.width) & (y < camera.height)), "a padding work-item loaded"
        empty = ~twins.has_surface(depth)[y, x]
        assert np.all(run.trace["fetch"][empty] == 0), "a pixel without a surface loaded more than its depth"


def test_ibao_slots_are_the_sample_instructions_with_padding_rows():
    """At 320 x 180 (padding rows 180-183) every trace entry in slot 2 + k is sample k's texel (the twin's)."""
    depth, normals = _holes(WIDE, 6)
    packed = twins.pack_normals(depth, normals, WIDE)
    params = IBAOParams.check(radius=1.2, samples=10, max_radius_px=9.0)
    run = trace_kernel("ibao", depth, WIDE, normals=normals, params=params)
    record = []
    twin = twins.ibao(depth, WIDE, packed, disk_pattern(10), radius=1.2, max_radius_px=9.0, bias=params.bias,
                      strength=params.strength, record=record, filtered=False)
    _check(run, record, WIDE)
    assert np.array_equal(run.output, twin)


def test_the_checks_can_fail():
    """A compacted trace (fetch = count so far, the old numbering) fails the slot check; a trace that misses
    a load the kernel made fails the load check."""
    depth, normals = _holes(CAMERA, 7)
    packed = twins.pack_normals(depth, normals, CAMERA)
    run = trace_kernel("ssao-raw", depth, CAMERA, normals=normals, record_loads=True, samples=12, seed=3)
    record = []
    params = SSAOParams.check(radius=1.0, samples=12, seed=3)
    twins.ssao(depth, CAMERA, packed, hemisphere_kernel(12, 3), rotation_tile(4, 3), radius=1.0, bias=params.bias,
               intensity=params.intensity, tile=4, record=record)
    _check(run, record, CAMERA)
    _assert_loads_are_the_trace(run)
    compacted = run.trace.copy()
    starts = np.r_[0, np.flatnonzero(np.diff(compacted["item"])) + 1]
    compacted["fetch"] = np.arange(compacted.size) - np.repeat(starts, np.diff(np.r_[starts, compacted.size]))
    assert not np.array_equal(compacted["fetch"], run.trace["fetch"])  # some sample was skipped
    with pytest.raises(AssertionError):
        _check(type(run)(compacted, run.output, run.global_size, run.local_size, run.texel_bytes), record, CAMERA)
    missing = np.delete(run.trace, np.flatnonzero(run.trace["fetch"] >= 2)[0])
    with pytest.raises(AssertionError):
        _assert_loads_are_the_trace(type(run)(missing, run.output, run.global_size, run.local_size,
                                              run.texel_bytes, run.loads))


def _deinterleave_record(ao, depth, axis):
    """The fetches of one de-interleaving pass (kernels/ibao.cl): own depth, then per tap depth and AO."""
    from ibao_cl.ibao import DEINTERLEAVE_TAPS

    h, w = depth.shape
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    surf = twins.has_surface(depth)
    record = [(twins.DEPTH, np.ones_like(surf), j, i)]
    for t in range(len(DEINTERLEAVE_TAPS)):
        offset = t - len(DEINTERLEAVE_TAPS) // 2
        qx, qy = (j + offset, i) if axis == "rows" else (j, i + offset)
        inside = surf & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
        d_q = depth[np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)]
        record += [(twins.DEPTH, inside, qx, qy), (twins.AO, inside & twins.has_surface(d_q), qx, qy)]
    return record


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
def test_deinterleave_traces(scene, local_size):
    """IBAO's de-interleaving passes: their traces slot by slot, and rows then columns is the twin's filter."""
    depth, normals, _ = trace_inputs(scene, CAMERA)
    noisy = np.random.default_rng(8).uniform(0, 1, depth.shape).astype(np.float32)
    noisy[~twins.has_surface(depth)] = 1.0
    rows = trace_kernel("ibao-deinterleave-rows", depth, CAMERA, normals=normals, ao=noisy, local_size=local_size)
    _check(rows, _deinterleave_record(noisy, depth, "rows"), CAMERA)
    columns = trace_kernel("ibao-deinterleave-columns", depth, CAMERA, normals=normals, ao=rows.output,
                           local_size=local_size)
    _check(columns, _deinterleave_record(rows.output, depth, "columns"), CAMERA)
    assert np.array_equal(columns.output, twins.ibao_deinterleave(noisy, depth))


def test_deinterleave_defaults_to_the_pipeline():
    """Without ``ao`` the passes filter what ibao() samples: columns of rows of the raw pass is ibao()'s AO."""
    depth, normals, _ = trace_inputs("sphere", CAMERA)
    columns = trace_kernel("ibao-deinterleave-columns", depth, CAMERA, normals=normals, samples=8)
    assert np.array_equal(columns.output, ibao_cl.ibao(depth, CAMERA, normals=normals, samples=8))
