"""Bad input gets a clear error that names the argument and what was expected."""

import inspect
import re

import numpy as np
import pytest

import ibao_cl
from ibao_cl import cli, methods
from ibao_cl.errors import InputError, InputTypeError

CAMERA = ibao_cl.Camera.from_fov(16, 12, 60.0)
DEPTH = np.full((12, 16), 3.0, np.float32)
RADIUS_RANGE = r"radius must be a finite number in \[1e-06, 1e\+08\] world units"
GAIN_RANGE = r"{} must be a finite number in \[0, 1e\+06\]"
TOLERANCE_RANGE = r"depth_tolerance must be a finite number in \[1e-06, 1e\+06\]"
DEPTH_RANGE = r"depth has \d+ pixels? with a surface outside the supported range \[0.0001, 1e\+06\] world units"
INTEGER_DEPTH = r"depth holds integers .* depth.astype\(np.float32\) \* metres_per_unit"
#: Every public method function of the registry (ssao and ssao-raw share one).
METHODS = {m.function.__name__: m.function for m in methods.METHODS.values()}


@pytest.mark.parametrize("method", METHODS.values(), ids=METHODS.keys())
@pytest.mark.parametrize("depth,message", [
    (np.ones(12), "depth must be a 2-D array"),
    (np.ones((12, 16, 1)), "depth must be a 2-D array"),
    (np.ones((0, 16)), "depth must not be empty"),
    (np.full((12, 16), "3"), "depth must hold real numbers"),
    (np.ones((12, 16), complex), "depth must hold real numbers"),
    (np.ones((12, 16), bool), "depth must hold real numbers"),
    (np.ones((12, 16), object), "depth must hold real numbers"),
    (np.ones((12, 15)), "camera is 16x12"),
])
def test_bad_depth(method, depth, message):
    with pytest.raises((ValueError, TypeError), match=message):
        method(depth, CAMERA)


@pytest.mark.parametrize("method", METHODS.values(), ids=METHODS.keys())
@pytest.mark.parametrize("normals,message", [
    (np.ones((12, 16)), r"normals must be a 3-D array \(H, W, 3\)"),
    (np.ones((12, 16, 4)), r"normals must have shape \(H, W, 3\)"),
    (np.ones((12, 15, 3)), "normals has shape"),
    (np.full((12, 16, 3), "x"), "normals must hold real numbers"),
])
def test_bad_normals(method, normals, message):
    with pytest.raises((ValueError, TypeError), match=message):
        method(DEPTH, CAMERA, normals=normals)


@pytest.mark.parametrize("method", METHODS.values(), ids=METHODS.keys())
@pytest.mark.parametrize("kwargs,message", [
    ({"samples": 0}, r"samples must be between [12] and 256"),
    ({"samples": 257}, r"samples must be between [12] and 256"),
    ({"samples": 4.0}, "samples must be an integer"),
    ({"samples": True}, "samples must be an integer"),
    ({"radius": 0.0}, RADIUS_RANGE),
    ({"radius": -1.0}, RADIUS_RANGE),
    ({"radius": float("nan")}, RADIUS_RANGE),
    ({"radius": float("inf")}, RADIUS_RANGE),
    ({"radius": 3.5e38}, RADIUS_RANGE + ".*scale-invariant"),
    ({"radius": 1e-7}, RADIUS_RANGE),
    ({"radius": "1"}, "radius must be a real number"),
])
def test_bad_common_parameters(method, kwargs, message):
    if "samples" in kwargs and "samples" not in inspect.signature(method).parameters:
        message = "samples"  # the ray-march limit counts rays and steps: a sample count is a TypeError
    with pytest.raises((ValueError, TypeError), match=message):
        method(DEPTH, CAMERA, **kwargs)


@pytest.mark.parametrize("kwargs,message", [
    ({"max_radius_px": 0.0}, r"max_radius_px must be a finite number in \(0, 10000\] pixels"),
    ({"max_radius_px": 1e5}, r"max_radius_px must be a finite number in \(0, 10000\] pixels"),
    ({"bias": float("nan")}, r"bias must be a finite number in \[-10, 10\]"),
    ({"bias": 1e39}, r"bias must be a finite number in \[-10, 10\]"),
    ({"strength": -0.5}, GAIN_RANGE.format("strength")),
    ({"strength": 1e39}, GAIN_RANGE.format("strength")),
    ({"mip_levels": 8}, "mip_levels must"),
    ({"mip_levels": -1}, "mip_levels must"),
])
def test_bad_ibao_parameters(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ibao_cl.ibao(DEPTH, CAMERA, **kwargs)


@pytest.mark.parametrize("kwargs,message", [
    ({"bias": -0.1}, r"bias must be a finite number in \[0, 1e\+08\] world units"),
    ({"bias": 1e39}, r"bias must be a finite number in \[0, 1e\+08\] world units"),
    ({"intensity": -1.0}, GAIN_RANGE.format("intensity")),
    ({"intensity": 1e39}, GAIN_RANGE.format("intensity")),
    ({"tile": 0}, "tile must be between 1 and 64"),
    ({"blur_radius": 0}, "radius must be between 1 and 8"),
    ({"depth_tolerance": 0.0}, TOLERANCE_RANGE),
    ({"depth_tolerance": 1e-40}, TOLERANCE_RANGE),
    ({"depth_tolerance": 1e7}, TOLERANCE_RANGE),
    ({"depth_tolerance": 0.0, "blur": False}, TOLERANCE_RANGE),  # checked even where unused
    ({"seed": -1}, "seed must be between"),
])
def test_bad_ssao_parameters(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ibao_cl.ssao(DEPTH, CAMERA, **kwargs)


@pytest.mark.parametrize("args,kwargs,message", [
    ((np.ones((12, 16)), np.ones((12, 15))), {}, "depth has shape"),
    ((np.ones((12, 16)), DEPTH), {"blur_radius": 9}, "blur_radius must be between 1 and 8"),
    ((np.ones((12, 16)), DEPTH), {"radius": 2}, "unexpected keyword argument .radius."),  # the AO radius: not a filter's
    ((np.ones((12, 16)), DEPTH), {"sigma": 0.0}, r"sigma must be a finite number in \[0.001, 1000\] pixels"),
    ((np.ones((12, 16)), DEPTH), {"sigma": 1e-200}, r"sigma must be a finite number in \[0.001, 1000\] pixels"),
    ((np.ones((12, 16)), DEPTH), {"depth_tolerance": 1e-40}, TOLERANCE_RANGE),
    ((np.ones((12, 16)), DEPTH), {"normals": np.ones((12, 16, 2))}, "normals must have shape"),
    ((np.ones((12, 16)), DEPTH), {"normal_power": -1}, "normal_power must be between 0 and 64"),  # no normals
    ((np.ones((12, 16)), DEPTH), {"normal_power": 1.5}, "normal_power must be an integer"),
    ((np.ones(16), DEPTH), {}, "ao must be a 2-D array"),
    ((np.full((12, 16), np.nan), DEPTH), {}, r"ao must hold ambient accessibility.*192 pixels are not \(192 NaN"),
    ((np.full((12, 16), np.inf), DEPTH), {}, r"ao must hold ambient accessibility.*\(0 NaN, 192 inf"),
    ((np.full((12, 16), 5.0), DEPTH), {}, r"ao must hold ambient accessibility.*finite ones from 5 to 5"),
    ((np.full((12, 16), -5.0), DEPTH), {}, r"ao must hold ambient accessibility.*finite ones from -5 to -5"),
    ((np.ones((12, 16)), np.full((12, 16), 1e-40, np.float32)), {}, DEPTH_RANGE),
    ((np.ones((12, 16)), np.full((12, 16), 3, np.uint16)), {}, INTEGER_DEPTH),
])
def test_bad_bilateral_input(args, kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ibao_cl.bilateral(*args, **kwargs)


def test_camera_must_be_a_camera():
    with pytest.raises(TypeError, match="camera must be an ibao_cl.Camera"):
        ibao_cl.ibao(DEPTH, (16, 12, 10.0, 10.0, 8.0, 6.0))


@pytest.mark.parametrize("kwargs,message", [
    ({"width": 0}, "width must be a positive integer"),
    ({"height": 2.5}, "height must be a positive integer"),
    ({"width": 70000}, "width must be at most 65536 pixels"),
    ({"fx": 0.0}, "fx must be > 0"),
    ({"fx": 1e6}, r"fx must be in \[0.001, 100000\] pixels"),
    ({"fy": 1e-4, "kind": "orthographic"}, r"fy must be in \[0.001, 100000\] pixels per world unit.*rescale"),
    ({"cx": 1e10}, r"cx must be within \+-100000 pixels"),
    ({"cy": -2e5}, r"cy must be within \+-100000 pixels"),
    ({"cy": float("nan")}, "cy must be finite"),
    ({"kind": "fisheye"}, "kind must be one of"),
])
def test_bad_camera(kwargs, message):
    fields = {"width": 16, "height": 12, "fx": 10.0, "fy": 10.0, "cx": 8.0, "cy": 6.0, **kwargs}
    with pytest.raises((ValueError, TypeError), match=message):
        ibao_cl.Camera(**fields)
    with pytest.raises(ValueError, match="fov_y_deg"):
        ibao_cl.Camera.from_fov(16, 12, 180.0)


@pytest.mark.parametrize("method", [ibao_cl.ssao, ibao_cl.ibao])
def test_float64_and_non_contiguous_inputs_are_converted(method):
    rng = np.random.default_rng(5)
    depth = rng.uniform(2.0, 4.0, (24, 32)).astype(np.float32)
    normals = rng.normal(size=(24, 32, 3)).astype(np.float32)
    camera = ibao_cl.Camera.from_fov(16, 12, 60.0)
    expected = method(np.ascontiguousarray(depth[::2, ::2]), camera, normals=np.ascontiguousarray(normals[::2, ::2]))
    got = method(depth[::2, ::2].astype(np.float64), camera, normals=normals[::2, ::2].astype(np.float64))
    assert np.array_equal(expected, got)


@pytest.mark.parametrize("method", [ibao_cl.ssao, ibao_cl.ibao])
@pytest.mark.parametrize("dtype", [np.uint16, np.int32, np.uint8])
def test_integer_depth_needs_a_scale(method, dtype):
    """An integer map's unit is unknown (millimetres? a 16-bit encoding?): convert it, do not guess."""
    with pytest.raises(InputTypeError, match=INTEGER_DEPTH):
        method(np.full((12, 16), 3, dtype), CAMERA)
    depth = np.full((12, 16), 3000, np.uint16).astype(np.float32) * 0.001  # as the message says
    assert np.array_equal(method(depth, CAMERA), method(DEPTH, CAMERA))


@pytest.mark.parametrize("method", METHODS.values(), ids=METHODS.keys())
@pytest.mark.parametrize("value", [1e-5, 2e6, 3.4e38, 1e-40, 1e39])
def test_depth_outside_the_range(method, value):
    """The message counts the pixels, gives their extremes and says how to rescale."""
    depth = DEPTH.astype(np.float64)
    depth[:2, :3] = value  # 1e39 becomes inf in float32: out of range, not silently "no surface"
    seen = re.escape(f"(values {value:.3g} to {value:.3g})")
    with pytest.raises(InputError, match=DEPTH_RANGE + f" {seen}.*scale-invariant"):
        method(depth, CAMERA)


@pytest.mark.parametrize("call,message", [
    (lambda: ibao_cl.profile("ibao", np.ones(12), CAMERA), "depth must be a 2-D array"),
    (lambda: ibao_cl.profile("ibao", np.float32(3.0), CAMERA), "depth must be a 2-D array"),
    (lambda: ibao_cl.profile("ibao", DEPTH, CAMERA, preset="bogus"), "preset must be one of"),
    (lambda: ibao_cl.profile("ibao", DEPTH, CAMERA, depth_bins=0), "depth_bins must be a positive integer"),
])
def test_profile_errors_are_the_library_errors(call, message):
    with pytest.raises(InputError, match=message):
        call()


@pytest.mark.parametrize("value", ["50", b"50", True, [50.0], None])
def test_camera_intrinsics_must_be_numbers(value):
    with pytest.raises(InputTypeError, match="Camera fx must be a number"):
        ibao_cl.Camera(16, 12, value, 50.0, 8.0, 6.0)
    assert ibao_cl.Camera(16, 12, np.float32(50.0), np.array(50.0), 8, 6).fx == 50.0


def test_a_device_list_that_names_nothing_is_a_usage_error(tmp_path, capsys):
    np.save(tmp_path / "d.npy", DEPTH)
    assert cli.main(["apply", str(tmp_path / "d.npy"), "--fov", "60", "--devices", ",,", "--out-dir",
                     str(tmp_path / "o")]) == 2
    assert "--devices ',,' names nothing" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
