"""Every kernel agrees with its NumPy twin (tests/twins.py) to 1e-4 -- on PoCL, bit for bit."""

import numpy as np
import pytest

import analytic
import ibao_cl
import twins
from ibao_cl import Camera
from ibao_cl.errors import InputError
from ibao_cl.bilateral import BilateralParams, enqueue_bilateral, spatial_weights
from ibao_cl.ibao import IBAOParams, enqueue_ibao, disk_pattern
from ibao_cl.ssao import SSAOParams, enqueue_ssao, hemisphere_kernel, rotation_tile
from twin_scenes import (CASES, PERSPECTIVE, SCENES, bumpy, camera_of, check_power_darkens_monotonically,
                         frame_and_normals, run_pass, scene_inputs)

TOLERANCE = 1e-4


def _assert_close(kernel, twin):
    assert kernel.dtype == np.float32 and kernel.shape == twin.shape
    assert np.all(np.isfinite(kernel))
    diff = np.abs(kernel.astype(np.float64) - twin)
    assert diff.max() <= TOLERANCE, f"max |kernel - twin| = {diff.max():.3g} at {np.unravel_index(diff.argmax(), diff.shape)}"


@pytest.mark.parametrize("scene,kind,given", CASES)
def test_normals_match_twin(scene, kind, given):
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given)
    _, packed = frame_and_normals(depth, camera, normals)
    twin = twins.packed_normals(depth, camera, normals)
    decoded_kernel, decoded_twin = np.stack(twins.oct_decode(packed), -1), np.stack(twins.oct_decode(twin), -1)
    assert np.abs(decoded_kernel - decoded_twin).max() <= TOLERANCE


def test_reconstructed_normals_are_exact_on_planes():
    camera = PERSPECTIVE
    for hit in (analytic.facing_plane(camera), analytic.inclined_plane(camera)):
        depth, exact = hit.float32()
        _, packed = frame_and_normals(depth, camera, None)
        decoded = np.stack(twins.oct_decode(packed), -1)
        assert np.abs(decoded - exact).max() < 2e-3  # 16-bit octahedral storage and float32 positions


@pytest.mark.parametrize("scene,kind,given", CASES)
@pytest.mark.parametrize("samples,radius", [(8, 0.7), (16, 1.5)])
def test_ssao_matches_twin(scene, kind, given, samples, radius):
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given)
    frame, packed = frame_and_normals(depth, camera, normals)
    params = SSAOParams.check(radius=radius, samples=samples, bias=None, intensity=1.3, tile=4, seed=7)
    kernel = run_pass(frame, enqueue_ssao, params)
    twin = twins.ssao(
        depth, camera, packed, hemisphere_kernel(samples, 7), rotation_tile(4, 7),
        radius=radius, bias=params.bias, intensity=1.3, tile=4,
    )
    _assert_close(kernel, twin)


#: Final exponents off 1: each bit of the eighths, whole parts 0 to 8, and the bounds of (0, 8].
POWERS = [0.125, 0.5, 0.875, 1.25, 1.375, 2.0, 2.625, 3.75, 8.0]


@pytest.mark.parametrize("scene,kind,given", CASES)
@pytest.mark.parametrize("power", [0.375, 1.625, 3.0])
def test_ssao_power_matches_twin_bit_for_bit(scene, kind, given, power):
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given)
    frame, packed = frame_and_normals(depth, camera, normals)
    params = SSAOParams.check(radius=1.2, samples=12, bias=None, intensity=1.3, tile=4, seed=7, power=power)
    kernel = run_pass(frame, enqueue_ssao, params)
    twin = twins.ssao(depth, camera, packed, hemisphere_kernel(12, 7), rotation_tile(4, 7),
                      radius=1.2, bias=params.bias, intensity=1.3, tile=4, power=power)
    assert np.array_equal(kernel.view(np.uint32), twin.view(np.uint32))


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("power", POWERS)
def test_ssao_power_lanes_match_twin_bit_for_bit(lanes, power):
    """Every lane count and every eighth: the kernel's x^power is the twin's, bit for bit."""
    camera = Camera.from_fov(53, 29, 60.0)  # partial work-groups
    depth, _ = bumpy(camera).float32()
    frame, packed = frame_and_normals(depth, camera, None, lanes=lanes)
    params = SSAOParams.check(radius=1.0, samples=12, intensity=1.5, seed=1, power=power)
    kernel = run_pass(frame, enqueue_ssao, params)
    twin = twins.ssao(depth, camera, packed, hemisphere_kernel(12, 1), rotation_tile(4, 1), radius=1.0,
                      bias=params.bias, intensity=1.5, tile=4, power=power)
    assert np.array_equal(kernel.view(np.uint32), twin.view(np.uint32))
    assert params.power_parts == divmod(round(power * 8), 8)


def test_ssao_power_one_is_the_estimate_itself():
    """power = 1 multiplies A by nothing but 1.0: the output before the exponent existed, bit for bit."""
    x = np.random.default_rng(4).uniform(0.0, 1.0, 100_000).astype(np.float32)
    x[:3] = (0.0, 1.0, np.float32(1e-30))
    assert np.array_equal(twins.final_power(x, 1.0).view(np.uint32), x.view(np.uint32))
    camera = PERSPECTIVE
    depth, normals = scene_inputs("bumpy", camera, True)
    frame, packed = frame_and_normals(depth, camera, normals)
    params = SSAOParams.check(radius=1.5, samples=16, intensity=2.0, power=1)
    kernel = run_pass(frame, enqueue_ssao, params)
    occluded = twins.ssao(depth, camera, packed, hemisphere_kernel(16), rotation_tile(4), radius=1.5,
                          bias=params.bias, intensity=2.0, tile=4, power=1.0)
    assert np.array_equal(kernel.view(np.uint32), occluded.view(np.uint32))
    # The library at the pre-exponent defaults (intensity 2, power 1), blurred and raw.
    for blur in (True, False):
        explicit = ibao_cl.ssao(depth, camera, normals=normals, intensity=2.0, power=1.0, blur=blur)
        assert np.array_equal(explicit, ibao_cl.ssao(depth, camera, normals=normals, intensity=2.0, power=1,
                                                     blur=blur))
    raw = ibao_cl.ssao(depth, camera, normals=normals, radius=1.5, intensity=2.0, power=1.0, blur=False)
    assert np.array_equal(raw, kernel)


def test_ssao_power_darkens_monotonically():
    """A larger exponent never brightens a pixel, and pixels without a surface stay exactly 1."""
    check_power_darkens_monotonically(ibao_cl.ssao)


@pytest.mark.parametrize("power", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("blur", [True, False], ids=["blurred", "raw"])
@pytest.mark.parametrize("scene", ["facing", "inclined-30", "inclined-70"])
def test_ssao_planes_stay_open_with_power(scene, blur, power):
    camera = Camera.from_fov(96, 72, 60.0)
    hit = analytic.named_plane(scene, camera)
    depth, normals = hit.float32()
    for given in (normals, None):
        ao = ibao_cl.ssao(depth, camera, normals=given, power=power, blur=blur)
        assert ao.min() >= 0.98


@pytest.mark.parametrize("power", [0.0, -1.0, 8.125, 9.0, 1.1, 1.0625, 1e-9, float("nan"), float("inf")])
def test_ssao_bad_power_raises_input_error(power):
    depth, _ = scene_inputs("facing", PERSPECTIVE, False)
    with pytest.raises(InputError, match="power"):
        ibao_cl.ssao(depth, PERSPECTIVE, power=power)
    with pytest.raises(InputError, match="power"):
        SSAOParams.check(power=power)


@pytest.mark.parametrize("power", ["1", True, None, [1.0]])
def test_ssao_bad_power_type(power):
    depth, _ = scene_inputs("facing", PERSPECTIVE, False)
    with pytest.raises(TypeError):
        ibao_cl.ssao(depth, PERSPECTIVE, power=power)


@pytest.mark.parametrize("scene,kind,given", CASES)
@pytest.mark.parametrize("samples,radius,max_px,mip_levels", [
    (8, 0.8, 32.0, 7), (16, 1.5, 6.0, 0), (12, 1.0, 20.0, 0), (10, 1.2, 24.0, 7),
])
def test_ibao_matches_twin(scene, kind, given, samples, radius, max_px, mip_levels):
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given)
    frame, packed = frame_and_normals(depth, camera, normals)
    params = IBAOParams.check(radius=radius, samples=samples, max_radius_px=max_px, bias=0.1, strength=1.2,
                              mip_levels=mip_levels)
    kernel = run_pass(frame, enqueue_ibao, params)
    twin = twins.ibao(depth, camera, packed, disk_pattern(samples), radius=radius, max_radius_px=max_px,
                      bias=0.1, strength=1.2, mip_levels=mip_levels)
    _assert_close(kernel, twin)


@pytest.mark.parametrize("scene,kind,given", CASES)
@pytest.mark.parametrize("max_px,mip_levels,interleaved,surfel_format", [
    (2.0, 3, True, "float"), (1.0, 7, False, "float"), (4.0, 7, True, "float"),
    (2.0, 3, True, "packed"), (6.0, 0, False, "packed"), (4.0, 7, True, "packed"),
])
def test_ibao_with_the_mip_chain_matches_twin(scene, kind, given, max_px, mip_levels, interleaved, surfel_format):
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given)
    frame, packed = frame_and_normals(depth, camera, normals)
    params = IBAOParams.check(radius=1.3, samples=12, max_radius_px=max_px, mip_levels=mip_levels,
                              pattern="interleaved" if interleaved else "fixed", surfel_format=surfel_format)
    kernel = run_pass(frame, enqueue_ibao, params)
    twin = twins.ibao(depth, camera, packed, disk_pattern(12), radius=1.3, max_radius_px=max_px, bias=params.bias,
                      strength=params.strength, interleaved=interleaved,
                      mip_levels=mip_levels, surfel_format=surfel_format)
    _assert_close(kernel, twin)


@pytest.mark.parametrize("width,height", [(1, 1), (37, 23), (320, 180), (1283, 719)])
@pytest.mark.parametrize("quantum,group_rows", [(16, 1), (16, 8), (64, 4)])
@pytest.mark.parametrize("levels", [1, 3, 7])
def test_chain_layout_keeps_every_level_apart(width, height, quantum, group_rows, levels):
    """Each level's texels lie inside the buffer, aligned for lane-vector stores; no level's padded stores (the
    whole work-groups of its pass) reach the frame's surfels or a level built before it; no two levels share a
    texel.  (Padded stores may touch the next level's rows: that level is built after and overwrites them.)"""
    from ibao_cl.ibao import chain_layout, mip_shapes
    from ibao_cl.runtime import LaunchShape

    frame = LaunchShape(width, height, quantum, group_rows)
    layout = chain_layout(frame, levels)
    owner = np.full(layout.texels, -1, np.int16)  # the level whose real texel each is
    owner[: frame.pitch * frame.height].reshape(frame.height, frame.pitch)[:, :width] = 0
    for m, shape in enumerate(mip_shapes(frame, levels)[1:], start=1):
        base, pitch = layout.level(m)
        assert base % quantum == 0 and pitch % quantum == 0 and shape.pitch <= pitch
        rows = base + pitch * np.arange(shape.rows)[:, None]
        stored = (rows + np.arange(shape.pitch)).ravel()
        assert stored.max() < layout.texels
        assert np.all((owner[stored] == -1) | (owner[stored] > m)), f"level {m} stores over a level it needs"
        real = (rows[: shape.height] + np.arange(shape.width)).ravel()
        assert np.all(owner[real] == -1), f"level {m} shares texels"
        owner[real] = m


def test_packed_surfels_bound_their_errors():
    """The packed word's closed forms: depth within 2^-16 of the float's (15 mantissa bits, rounded) over the
    whole depth range, the tilt within 2^-6 of the value (5 mantissa bits) over [2^-4, 2^4) and clamped to
    its ends outside, word 0 without a surface; the decoded area is d^2 t (orthographic: t)."""
    rng = np.random.default_rng(11)
    d = np.float32(10.0) ** rng.uniform(-4, 6, 20000).astype(np.float32)
    t = np.float32(2.0) ** rng.uniform(-4, 3.99, d.size).astype(np.float32)
    depth, area = twins.unpack_surfels(twins.pack_surfels(np.ones(d.size, bool), d, t))
    assert np.all(np.abs(depth / d - 1) <= 2.0 ** -16)
    tilt = area.astype(np.float64) / depth.astype(np.float64) ** 2
    assert np.all(np.abs(tilt / t - 1) <= 2.0 ** -6 + 1e-6)
    edges = twins.unpack_surfels(twins.pack_surfels(np.ones(2, bool), np.ones(2, np.float32),
                                                    np.array([1e-3, 1e3], np.float32)), ortho=True)[1]
    assert edges[0] == 2.0 ** -4 and edges[1] == 2.0 ** 3 * (1 + 31 / 32)
    none = twins.pack_surfels(np.zeros(1, bool), np.float32([2.0]), np.float32([1.0]))
    assert none[0] == 0 and twins.unpack_surfels(none, ortho=True)[1][0] == 0.0


def test_surfel_mip_chain_keeps_area_and_plane_depth():
    """The chain's closed forms: a level's areas sum to a quarter of the level below's (every texel's area
    per pixel is the mean of its children's), and a level of a constant depth holds that depth; shapes are
    ceil(W / 2^m) x ceil(H / 2^m)."""
    rng = np.random.default_rng(5)
    area = rng.uniform(0.5, 2.0, (37, 23)).astype(np.float32)
    area[rng.random(area.shape) < 0.2] = 0.0  # empty texels weigh nothing
    depth = np.where(area > 0, np.float32(3.25), np.float32(0.0))
    chain = twins.ibao_surfel_mip(depth, area, 5)
    for m, (d, a) in enumerate(chain):
        assert d.shape == (-(-37 // 2 ** m), -(-23 // 2 ** m))
        np.testing.assert_allclose(a.astype(np.float64).sum() * 4.0 ** m, area.astype(np.float64).sum(), rtol=1e-5)
        np.testing.assert_allclose(d[a > 0], 3.25, rtol=1e-6)  # sum(a d) / sum(a), rounded once per step
        assert np.all(d[a == 0] == 0)


@pytest.mark.parametrize("scene", list(SCENES))
@pytest.mark.parametrize("radius,tolerance,normal_power", [(1, 0.1, 0), (2, 0.05, 0), (3, 0.2, 4)])
def test_bilateral_matches_twin(scene, radius, tolerance, normal_power):
    camera = PERSPECTIVE
    depth, _ = scene_inputs(scene, camera, False)
    frame, packed = frame_and_normals(depth, camera, None)
    rng = np.random.default_rng(3)
    noisy = rng.uniform(0.2, 1.0, depth.shape).astype(np.float32)
    ao_in, copied = frame.runtime.upload_image("test:noisy", noisy, frame.shape)
    params = BilateralParams.check(blur_radius=radius, depth_tolerance=tolerance, normal_power=normal_power)
    rt = frame.runtime
    out = rt.buffer("test:out", frame.shape.padded_pixels * 4)
    done = enqueue_bilateral(frame, params, ao_in, out, wait_for=[copied])
    kernel = rt.download_image(out, frame.shape, wait_for=[done])
    twin = twins.bilateral(noisy, depth, spatial_weights(radius, float(radius)), radius=radius,
                           depth_tolerance=tolerance, packed=packed, normal_power=normal_power)
    _assert_close(kernel, twin)


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("radius,tolerance,normal_power", [(2, 0.1, 0), (1, 0.05, 0), (3, 0.3, 4), (8, 0.2, 2)])
def test_bilateral_row_loads_match_twin_bit_for_bit(lanes, radius, tolerance, normal_power):
    """The filter's row loads (interior work-items) and per-texel reads (edges, LANES = 1) give the twin's bits.

    99 columns leave a partial work-group and an edge work-item at both ends of every row; holes (inf, NaN,
    negative depth) and given normals (the normal term) on the way.
    """
    camera = Camera.from_fov(99, 21, 60.0)
    depth, normals = bumpy(camera).float32()
    frame, packed = frame_and_normals(depth, camera, normals, lanes=lanes)
    noisy = np.random.default_rng(11).uniform(0.0, 1.0, depth.shape).astype(np.float32)
    rt = frame.runtime
    ao_in, copied = rt.upload_image("test:noisy", noisy, frame.shape)
    params = BilateralParams.check(blur_radius=radius, depth_tolerance=tolerance, normal_power=normal_power)
    out = rt.buffer("test:out", frame.shape.padded_pixels * 4)
    done = enqueue_bilateral(frame, params, ao_in, out, wait_for=[copied])
    kernel = rt.download_image(out, frame.shape, wait_for=[done])
    twin = twins.bilateral(noisy, depth, spatial_weights(radius, float(radius)), radius=radius,
                           depth_tolerance=tolerance, packed=packed, normal_power=normal_power)
    assert np.array_equal(kernel.view(np.uint32), twin.view(np.uint32))


@pytest.mark.parametrize("method", ["ssao", "ibao", "normals"])
def test_lane_counts_give_identical_bits(method):
    """One pixel per work-item (GPUs, traced builds) and SIMD lanes (CPUs) compute the same bits."""
    camera = Camera.from_fov(53, 29, 60.0)  # widths that leave partial work-groups
    depth, _ = bumpy(camera).float32()
    results = []
    for lanes in (1, 4, 8, 16):
        frame, packed = frame_and_normals(depth, camera, None, lanes=lanes)
        if method == "normals":
            results.append(packed)
        elif method == "ssao":
            results.append(run_pass(frame, enqueue_ssao, SSAOParams.check(
                radius=1.0, samples=12, bias=None, intensity=1.0, tile=4, seed=1)))
        else:
            results.append(run_pass(frame, enqueue_ibao, IBAOParams.check(
                radius=1.0, samples=12, max_radius_px=16.0, bias=0.1, strength=1.0)))
    for other in results[1:]:
        assert np.array_equal(results[0], other)
