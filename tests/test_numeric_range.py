"""The supported numeric range: an AO image is finite and in [0, 1], or a clear error.

The range lives in ``ibao_cl._checks`` (with why each bound is where it is).
Here: every example of the issue is refused with an error naming the
argument; values just inside the range give finite AO in [0, 1] with empty
pixels exactly 1; and the scale invariance the error messages recommend
("multiply depth, radius and SSAO's bias by one factor") holds bit for bit
for powers of two across the whole depth range.
"""

import re

import numpy as np
import pytest

import ibao_cl
from ibao_cl import Camera, _checks, cli
from ibao_cl.errors import InputError, InputTypeError

F32 = np.float32
LO, HI = F32(_checks.DEPTH_RANGE[0]), F32(_checks.DEPTH_RANGE[1])
CAMERA16 = Camera.from_fov(16, 16, 60.0)


def _flt_max_background():
    depth = np.full((16, 16), 5.0, F32)
    depth[8:] = 3.4e38
    return depth


def _named(name):
    """An error message that starts with the argument's name (``Camera cx ...`` for intrinsics)."""
    return rf"^(Camera )?{name}\b"


# ---- the issue's examples ------------------------------------------------------------

EXAMPLES = {
    "ibao, FLT_MAX background": ("depth", lambda: ibao_cl.ibao(_flt_max_background(), CAMERA16)),
    "ibao, depth 1e-25": ("depth", lambda: ibao_cl.ibao(np.full((16, 16), 1e-25, F32), CAMERA16)),
    "ibao, 1x9 denormals": ("depth", lambda: ibao_cl.ibao(np.full((1, 9), 1.4e-45, F32), Camera.from_fov(9, 1, 60))),
    "ibao, FLT_MAX depth (float64)": ("depth", lambda: ibao_cl.ibao(np.full((4, 4), 1e39), Camera.from_fov(4, 4, 60))),
    "ssao, denormal depth": ("depth", lambda: ibao_cl.ssao(np.array([[2e-41]], F32), Camera.from_fov(1, 1, 60))),
    "bilateral, denormal depth": ("depth", lambda: ibao_cl.bilateral(np.array([[0.5]], F32), np.array([[1e-40]], F32))),
    "ibao radius=3.5e38": ("radius", lambda: ibao_cl.ibao(np.full((16, 16), 5.0, F32), CAMERA16, radius=3.5e38)),
    "ibao strength=1e39": ("strength", lambda: ibao_cl.ibao(np.full((16, 16), 5.0, F32), CAMERA16, strength=1e39)),
    "ssao intensity=1e39": ("intensity", lambda: ibao_cl.ssao(np.full((16, 16), 5.0, F32), CAMERA16, intensity=1e39)),
    "ssao depth_tolerance=1e-40": ("depth_tolerance",
                                   lambda: ibao_cl.ssao(np.full((16, 16), 5.0, F32), CAMERA16, depth_tolerance=1e-40)),
    "Camera cx=1e10": ("cx", lambda: Camera(8, 8, 7, 7, cx=1e10, cy=4)),
    "bilateral normal_power without normals": (
        "normal_power", lambda: ibao_cl.bilateral(np.full((4, 4), 0.5), np.ones((4, 4)), normal_power=-3)),
}


@pytest.mark.parametrize("example", EXAMPLES)
def test_issue_examples_are_refused_with_the_argument_named(example):
    name, call = EXAMPLES[example]
    with pytest.raises(InputError, match=_named(name)):
        call()


def test_depth_error_counts_pixels_and_gives_their_values():
    with pytest.raises(InputError) as info:
        ibao_cl.ibao(_flt_max_background(), CAMERA16)
    message = str(info.value)
    assert "128 pixels" in message and "3.4e+38 to 3.4e+38" in message
    assert "[0.0001, 1e+06] world units" in message and "inf" in message


def test_flt_max_background_as_inf_is_what_the_message_asks_for():
    depth = _flt_max_background()
    depth[depth > HI] = np.inf
    ao = ibao_cl.ibao(depth, CAMERA16)
    assert np.all(np.isfinite(ao)) and np.all(ao[8:] == 1.0) and 0.0 <= ao.min() <= ao.max() <= 1.0


@pytest.mark.parametrize("method", ["ibao", "ssao", "bilateral"])
@pytest.mark.parametrize("dtype", [np.uint16, np.int64])
def test_integer_depth_is_refused_with_the_conversion(method, dtype):
    depth = np.full((16, 16), 5000, dtype)
    calls = {
        "ibao": lambda: ibao_cl.ibao(depth, CAMERA16),
        "ssao": lambda: ibao_cl.ssao(depth, CAMERA16),
        "bilateral": lambda: ibao_cl.bilateral(np.full((16, 16), 0.5), depth),
    }
    with pytest.raises(InputTypeError, match=_named("depth") + r".*depth\.astype\(np\.float32\) \* metres_per_unit"):
        calls[method]()


@pytest.mark.parametrize("ao", [np.nan, np.inf, -np.inf, 5.0, -5.0, 1.0 + 1e-6, -1e-7])
def test_bilateral_refuses_ao_outside_zero_one(ao):
    image = np.full((6, 7), 0.5, F32)
    image[2, 3] = ao
    depth = np.full((6, 7), 2.0, F32)
    depth[2, 3] = np.inf  # even where there is no surface: 0 * NaN would spread to the neighbours
    with pytest.raises(InputError, match=_named("ao") + ".*1 pixel is not"):
        ibao_cl.bilateral(image, depth)


# ---- values just inside the range -------------------------------------------------------


def _edge_depth(shape, rng):
    """Depths at and just inside both bounds, a mid value, and every kind of hole."""
    values = [LO, np.nextafter(LO, F32(1)), HI, np.nextafter(HI, F32(0)), F32(1.0), F32(np.sqrt(LO * HI))]
    depth = rng.choice(np.array(values, F32), shape)
    holes = rng.random(shape) < 0.2
    depth[holes] = rng.choice(np.array([np.inf, np.nan, 0.0, -1.0, -np.inf], F32), int(holes.sum()))
    return depth


EDGE_CAMERAS = {
    "perspective-fmin": dict(fx=_checks.FOCAL_RANGE[0], fy=_checks.FOCAL_RANGE[0]),
    "perspective-fmax": dict(fx=_checks.FOCAL_RANGE[1], fy=_checks.FOCAL_RANGE[1]),
    "perspective-mixed": dict(fx=_checks.FOCAL_RANGE[0], fy=_checks.FOCAL_RANGE[1], cx=-_checks.PRINCIPAL_POINT_MAX,
                              cy=_checks.PRINCIPAL_POINT_MAX),
    "orthographic-fmin": dict(fx=_checks.FOCAL_RANGE[0], fy=_checks.FOCAL_RANGE[0], kind="orthographic"),
    "orthographic-fmax": dict(fx=_checks.FOCAL_RANGE[1], fy=_checks.FOCAL_RANGE[1], kind="orthographic",
                              cx=_checks.PRINCIPAL_POINT_MAX),
}
EDGE_PARAMS = {
    "ibao": [dict(radius=_checks.RADIUS_RANGE[0]), dict(radius=_checks.RADIUS_RANGE[1]),
             dict(max_radius_px=_checks.MAX_RADIUS_PX_MAX, strength=_checks.GAIN_RANGE[1]),
             dict(bias=_checks.IBAO_BIAS_RANGE[0], strength=0.0, mip_levels=0),
             dict(bias=_checks.IBAO_BIAS_RANGE[1], max_radius_px=1e-3, mip_levels=0),
             dict(max_radius_px=1e-3, mip_levels=7), dict(max_radius_px=_checks.MAX_RADIUS_PX_MAX, mip_levels=7)],
    "ssao": [dict(radius=_checks.RADIUS_RANGE[0], depth_tolerance=_checks.TOLERANCE_RANGE[0]),
             dict(radius=_checks.RADIUS_RANGE[1], depth_tolerance=_checks.TOLERANCE_RANGE[1]),
             dict(bias=_checks.SSAO_BIAS_RANGE[1], intensity=_checks.GAIN_RANGE[1]),
             dict(bias=0.0, intensity=0.0, blur_radius=8)],
    "ssao-raw": [dict(radius=_checks.RADIUS_RANGE[0]), dict(radius=_checks.RADIUS_RANGE[1]),
                 dict(bias=_checks.SSAO_BIAS_RANGE[1], intensity=_checks.GAIN_RANGE[1])],
    "bilateral": [dict(depth_tolerance=_checks.TOLERANCE_RANGE[0], sigma=_checks.SIGMA_RANGE[0]),
                  dict(depth_tolerance=_checks.TOLERANCE_RANGE[1], sigma=_checks.SIGMA_RANGE[1], blur_radius=8),
                  dict(normal_power=64)],
}


def _run(method, depth, camera, normals, params):
    if method == "ibao":
        return ibao_cl.ibao(depth, camera, normals=normals, **params)
    if method == "bilateral":
        ao = np.random.default_rng(1).choice(np.array([0.0, 0.3, 1.0], F32), depth.shape)
        return ibao_cl.bilateral(ao, depth, normals=normals, **params)
    return ibao_cl.ssao(depth, camera, normals=normals, blur=method == "ssao", **params)


def _assert_accessibility(ao, depth):
    assert ao.dtype == F32 and ao.shape == depth.shape
    assert np.all(np.isfinite(ao)) and ao.min() >= 0.0 and ao.max() <= 1.0
    with np.errstate(invalid="ignore"):
        empty = ~((depth > 0) & (depth < np.inf))
    assert np.all(ao[empty] == 1.0)


@pytest.mark.parametrize("given_normals", [False, True], ids=["reconstructed", "given"])
@pytest.mark.parametrize("camera", EDGE_CAMERAS)
@pytest.mark.parametrize("method", EDGE_PARAMS)
def test_values_just_inside_the_range_give_accessibility(method, camera, given_normals):
    rng = np.random.default_rng(7)
    height, width = 11, 13
    intrinsics = {"cx": width / 2, "cy": height / 2, **EDGE_CAMERAS[camera]}
    cam = Camera(width, height, **intrinsics)
    depth = _edge_depth((height, width), rng)
    normals = rng.normal(size=(height, width, 3)).astype(F32) if given_normals else None
    for params in EDGE_PARAMS[method]:
        _assert_accessibility(_run(method, depth, cam, normals, params), depth)


def test_an_image_as_large_as_the_camera_allows_is_accepted():
    """The image side bound is the camera's; a 1-pixel-high strip at the bound runs."""
    width = _checks.IMAGE_SIDE_MAX
    depth = np.full((1, width), 2.0, F32)
    _assert_accessibility(ibao_cl.ibao(depth, Camera.from_fov(width, 1, 60.0), samples=4), depth)


def test_just_outside_the_depth_range_is_refused():
    for value in (np.nextafter(LO, F32(0)), np.nextafter(HI, F32(np.inf))):
        depth = np.full((4, 4), 1.0, F32)
        depth[1, 2] = value
        with pytest.raises(InputError, match=_named("depth") + " has 1 pixel with a surface outside"):
            ibao_cl.ssao(depth, Camera.from_fov(4, 4, 60.0))


# ---- scale invariance: what the messages tell users to do ----------------------------------


def _scene(shape=(12, 16)):
    """Smooth slopes from 1.2 to 3.4, a step, a flat patch and holes."""
    y, x = np.mgrid[0:shape[0], 0:shape[1]]
    depth = (2.0 + 0.6 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.05 * x).astype(F32)
    depth[7:9, 10:12] = 1.2
    depth[3, 4], depth[0, 0], depth[5, 9] = np.inf, np.nan, 0.0
    return depth


SCALE_METHODS = {
    "ibao": lambda d, cam, r: ibao_cl.ibao(d, cam, radius=r, samples=16),
    "ssao": lambda d, cam, r: ibao_cl.ssao(d, cam, radius=r, samples=16, bias=0.01 * r),
    "ssao-raw": lambda d, cam, r: ibao_cl.ssao(d, cam, radius=r, samples=16, bias=0.01 * r, blur=False),
    "bilateral": lambda d, cam, r: ibao_cl.bilateral(np.clip(np.nan_to_num(_scene() / 4, nan=1.0), 0, 1), d),
}


@pytest.mark.parametrize("method", SCALE_METHODS)
@pytest.mark.parametrize("focal", [_checks.FOCAL_RANGE[0], 10.0, _checks.FOCAL_RANGE[1]])
def test_perspective_ao_is_scale_invariant_across_the_range(method, focal):
    """depth and radius times 2^k give the same bits for every k that keeps the depths in range."""
    depth = _scene()
    camera = Camera(16, 12, focal, focal, 8.0, 6.0)
    run = SCALE_METHODS[method]
    expected = run(depth, camera, 0.7)
    for k in (-13, -7, 7, 17):  # 1.2 * 2^-13 = 1.5e-4 ... 3.4 * 2^17 = 4.5e5
        scale = 2.0**k
        assert np.array_equal(run(depth * F32(scale), camera, 0.7 * scale), expected), k


@pytest.mark.parametrize("method", ["ibao", "ssao", "ssao-raw"])
def test_orthographic_ao_is_scale_invariant_with_pixels_per_unit(method):
    """Orthographic: depth and radius times 2^k, pixels_per_unit over 2^k."""
    depth = _scene()
    run = SCALE_METHODS[method]
    expected = run(depth, Camera.orthographic(16, 12, 10.0), 0.7)
    for k in (-13, -5, 5, 13):  # pixels_per_unit from 8e4 down to 1.2e-3
        scale = 2.0**k
        camera = Camera.orthographic(16, 12, 10.0 / scale)
        assert np.array_equal(run(depth * F32(scale), camera, 0.7 * scale), expected), k


# ---- the command line's integer maps -----------------------------------------------------


def test_cli_converts_integer_maps_with_its_scale(tmp_path):
    """``apply`` turns an integer map into float depth with --scale before the library sees it."""
    millimetres = np.full((12, 16), 2000, np.uint16)
    millimetres[:, 8:] = 0  # no surface
    source, out = tmp_path / "depth.npy", tmp_path / "ao.npy"
    np.save(source, millimetres)
    assert cli.main(["apply", str(source), "--fov", "60", "--scale", "0.001", "--out", str(out)]) == 0
    ao = np.load(out)
    assert ao.shape == (12, 16) and np.all(np.isfinite(ao)) and np.all(ao[:, 8:] == 1.0)


def test_cli_refuses_an_out_of_range_depth_instead_of_writing_nan(tmp_path, capsys):
    source, out = tmp_path / "depth.npy", tmp_path / "ao.npy"
    np.save(source, _flt_max_background())
    assert cli.main(["apply", str(source), "--fov", "60", "--out", str(out)]) == 2
    assert re.search(r"error: depth has 128 pixels with a surface outside", capsys.readouterr().err)
    assert not out.exists()
