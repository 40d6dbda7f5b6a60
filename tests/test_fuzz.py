"""Seeded fuzz of every public method: an AO image is finite and in [0, 1], or a clear error.

Each case draws a small depth map (extreme finite depths -- denormals, 1e-30,
FLT_MAX, values at the bounds of the supported range -- holes, NaN/inf
mixtures, float32/float64/float16 and integer dtypes), a perspective or
orthographic camera (intrinsics at and beyond their bounds), normals or none
(zero, NaN, inf, huge, tiny) and the method's parameters at their extremes.
An oracle restates the documented range (``ibao_cl._checks``): a case inside
it must return float32 values, finite, in [0, 1], and exactly 1 where there
is no surface; a case outside it must raise ``InputError`` naming an argument
that is out of range.  Anything else is a wrong output.

``IBAO_CL_FUZZ_CASES`` sets the cases per method (default 200, for CI); the
soak run uses 10,000.  ``IBAO_CL_FUZZ_SEED`` changes the draw, and
``IBAO_CL_FUZZ_REPORT`` names a JSON file that receives the counts.  A case is
reproduced by ``draw_case(method, index, seed)``.
"""

from __future__ import annotations

import json
import os
import re
import traceback

import numpy as np
import pytest

import ibao_cl
from ibao_cl import _checks
from ibao_cl.errors import InputError

CASES = int(os.environ.get("IBAO_CL_FUZZ_CASES", "200"))
SEED = int(os.environ.get("IBAO_CL_FUZZ_SEED", "0"))
REPORT = os.environ.get("IBAO_CL_FUZZ_REPORT")
METHODS = ("ibao", "ssao", "ssao-raw", "bilateral", "hbao", "gtao", "vbao", "ssrt")  # new ones last: seeds stay
#: The horizon methods, fuzzed over depth, camera, normals, radius and their (even) sample counts.
HORIZON = {"hbao": ibao_cl.hbao, "gtao": ibao_cl.gtao, "vbao": ibao_cl.vbao}
HORIZON_SAMPLES = (2, 8, 16)
#: Few sample counts: each builds its own programs once per session.
SAMPLES = (1, 7, 16)
#: Share of cases with one argument outside its range.
BAD_SHARE = 0.35

F32 = np.float32
FLT_MAX = float(np.finfo(F32).max)
DEPTH_LO, DEPTH_HI = F32(_checks.DEPTH_RANGE[0]), F32(_checks.DEPTH_RANGE[1])
#: Depths just inside the range, and no-surface markers.
EDGE_DEPTHS = (DEPTH_LO, np.nextafter(DEPTH_LO, F32(1)), DEPTH_HI, np.nextafter(DEPTH_HI, F32(0)))
NO_SURFACE = (np.inf, np.nan, 0.0, -0.0, -1.0, -np.inf, -FLT_MAX, -1.4e-45)
#: Finite positive depths outside the range (the issue's examples among them).
EXTREME_DEPTHS = (1.4e-45, 2e-41, 1e-40, 1e-38, 1e-30, 1e-25, 1e-18, float(np.nextafter(DEPTH_LO, F32(0))),
                  float(np.nextafter(DEPTH_HI, F32(np.inf))), 2.5e19, 1e20, 3.4e38, FLT_MAX)


# ---- drawing cases ----------------------------------------------------------------


def _log_uniform(rng, lo, hi, size=None):
    return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size)


def _pick(rng, values):
    return values[rng.integers(len(values))]


def _depth_field(rng, shape):
    """Depths with a surface, inside the range: log-uniform, smooth, steps, flat or bound values."""
    kind = _pick(rng, ("log", "smooth", "steps", "flat", "edges"))
    scale = _log_uniform(rng, *_checks.DEPTH_RANGE)
    if kind == "log":
        depth = _log_uniform(rng, *_checks.DEPTH_RANGE, shape)
    elif kind == "smooth":
        y, x = np.mgrid[0:shape[0], 0:shape[1]]
        wave = np.sin(x / rng.uniform(0.5, 6.0)) * np.cos(y / rng.uniform(0.5, 6.0))
        depth = scale * (1.0 + rng.uniform(0.0, 0.9) * wave + rng.uniform(-0.1, 0.1) * x)
    elif kind == "steps":
        depth = rng.choice([scale, scale * rng.uniform(1.0, 10.0), *EDGE_DEPTHS], shape)
    elif kind == "flat":
        depth = np.full(shape, scale)
    else:
        depth = rng.choice(EDGE_DEPTHS, shape)
    return np.clip(depth, *_checks.DEPTH_RANGE)


def draw_depth(rng, shape, bad: bool):
    """A depth map with holes; ``bad``: some finite depths outside the range, or integers."""
    depth = _depth_field(rng, shape).astype(np.float64)
    holes = rng.random(shape) < rng.uniform(0.0, 0.7)
    depth[holes] = rng.choice(NO_SURFACE, int(holes.sum()))
    dtype = _pick(rng, (F32,) * 8 + (np.float64, np.float16))
    if bad:
        if rng.random() < 0.1:
            counts = np.clip(np.nan_to_num(depth, posinf=0.0, neginf=0.0), 0, 60000)
            return counts.astype(_pick(rng, (np.uint16, np.int32)))
        extreme = EXTREME_DEPTHS + ((1e39, 1e-50) if dtype == np.float64 else ())
        spots = rng.random(shape) < rng.uniform(0.0, 1.0)
        spots.flat[rng.integers(spots.size)] = True
        depth[spots] = rng.choice(extreme, int(spots.sum()))
    with np.errstate(over="ignore"):
        return depth.astype(dtype)


def _focal(rng, height, ortho, depth_scale, bad):
    lo, hi = _checks.FOCAL_RANGE
    if bad:
        return _pick(rng, (lo / 2, hi * 2, 1e10, 1e-10, 0.0, -1.0, np.nan, np.inf))
    mode = rng.integers(3)
    if mode == 0:
        return _pick(rng, (lo, hi))
    if mode == 1:
        return _log_uniform(rng, lo, hi)
    if ortho:  # a view some depths across
        return float(np.clip(height / (depth_scale * rng.uniform(0.2, 5.0)), lo, hi))
    return (height / 2) / np.tan(np.radians(rng.uniform(5.0, 150.0)) / 2)


def _centre(rng, size, bad):
    limit = _checks.PRINCIPAL_POINT_MAX
    if bad:
        return _pick(rng, (1e10, -1e10, -1.5 * limit, 2 * limit, np.nan))
    return _pick(rng, (size / 2, 0.0, size, limit, -limit, rng.uniform(-limit, limit), rng.uniform(0, size)))


def draw_camera(rng, shape, depth_scale, bad):
    """``Camera`` keyword arguments: perspective or orthographic, intrinsics at or beyond their bounds."""
    height, width = shape
    ortho = rng.random() < 0.4
    wrong = _pick(rng, ("fx", "fy", "cx", "cy")) if bad else None
    fx = _focal(rng, height, ortho, depth_scale, wrong == "fx")
    fy = fx if rng.random() < 0.6 and wrong != "fy" else _focal(rng, height, ortho, depth_scale, wrong == "fy")
    return dict(width=width, height=height, fx=fx, fy=fy, cx=_centre(rng, width, wrong == "cx"),
                cy=_centre(rng, height, wrong == "cy"), kind="orthographic" if ortho else "perspective")


def draw_normals(rng, shape):
    """None, or raw normals with zero, NaN, inf, huge and tiny vectors among them."""
    if rng.random() < 0.5:
        return None
    normals = rng.normal(size=shape + (3,))
    odd = rng.random(shape) < rng.uniform(0.0, 0.3)
    normals[odd] = rng.choice([0.0, np.nan, np.inf, -np.inf, 1e30, 1e-30, 1e-45], (int(odd.sum()), 3))
    with np.errstate(over="ignore"):
        return normals.astype(_pick(rng, (F32, np.float64)))


def _scalar(rng, bounds, bad, *, typical=None, log=False, outside=()):
    """A parameter at a bound, typical, log- or uniformly drawn in ``bounds``; ``bad``: outside them."""
    lo, hi = bounds
    if bad:
        return _pick(rng, tuple(outside) + (np.nan, np.inf, -np.inf))
    choices = [lo, hi, rng.uniform(lo, hi)]
    if log and lo > 0:
        choices.append(_log_uniform(rng, lo, hi))
    if typical is not None:
        choices += [typical] * 2
    return float(_pick(rng, choices))


def draw_radius(rng, depth_scale, bad):
    lo, hi = _checks.RADIUS_RANGE
    typical = float(np.clip(depth_scale * 10.0 ** rng.uniform(-2.0, 0.5), lo, hi))
    return _scalar(rng, (lo, hi), bad, typical=typical, log=True, outside=(0.0, -1.0, lo / 10, hi * 10, 3.5e38))


def _params(rng, method, depth_scale, wrong):
    """The method's keyword arguments; ``wrong`` names the one to put out of range (or None)."""
    def pick(name, bounds, **kw):
        return _scalar(rng, bounds, wrong == name, **kw)

    if method == "bilateral":
        return dict(
            blur_radius=int(rng.integers(1, 5)) if wrong != "blur_radius" else _pick(rng, (0, 9, -1)),
            sigma=None if rng.random() < 0.5 else pick("sigma", _checks.SIGMA_RANGE, log=True,
                                                       outside=(0.0, 1e-4, 1e4)),
            depth_tolerance=pick("depth_tolerance", _checks.TOLERANCE_RANGE, typical=0.1, log=True,
                                 outside=(0.0, 1e-40, 1e-7, 1e7)),
            normal_power=int(_pick(rng, (0, 1, 8))) if wrong != "normal_power" else _pick(rng, (-1, 65)),
        )
    if method in HORIZON:
        return dict(radius=draw_radius(rng, depth_scale, wrong == "radius"),
                    samples=int(_pick(rng, HORIZON_SAMPLES)))
    if method == "ssrt":  # the ray march: few rays and steps, thickness left to its default (R / 2)
        return dict(radius=draw_radius(rng, depth_scale, wrong == "radius"), rays=int(_pick(rng, (1, 4, 9))),
                    steps=int(_pick(rng, (1, 3, 8))))
    params = dict(radius=draw_radius(rng, depth_scale, wrong == "radius"), samples=int(_pick(rng, SAMPLES)))
    if method == "ibao":
        params.update(
            max_radius_px=pick("max_radius_px", (1e-3, _checks.MAX_RADIUS_PX_MAX), typical=32.0, log=True,
                               outside=(0.0, -1.0, 2e4, 1e30)),
            bias=pick("bias", _checks.IBAO_BIAS_RANGE, typical=0.05, outside=(-11.0, 11.0, 1e39)),
            strength=pick("strength", _checks.GAIN_RANGE, typical=1.0, outside=(-0.5, 2e6, 1e39)),
            mip_levels=int(rng.integers(0, 8)),
        )
    else:
        params.update(
            bias=None if rng.random() < 0.4 else pick("bias", _checks.SSAO_BIAS_RANGE,
                                                      typical=0.02 * params["radius"], outside=(-0.1, 1e9, 1e39)),
            intensity=pick("intensity", _checks.GAIN_RANGE, typical=2.0, outside=(-1.0, 2e6, 1e39)),
        )
        if method == "ssao":
            params.update(blur_radius=int(rng.integers(1, 4)),
                          depth_tolerance=pick("depth_tolerance", _checks.TOLERANCE_RANGE, typical=0.1, log=True,
                                               outside=(0.0, 1e-40, 1e-7, 1e7)))
    return params


PARAMETERS = {
    "ibao": ("radius", "max_radius_px", "bias", "strength"),
    "ssao": ("radius", "bias", "intensity", "depth_tolerance"),
    "ssao-raw": ("radius", "bias", "intensity"),
    "bilateral": ("blur_radius", "sigma", "depth_tolerance", "normal_power"),
    **{name: ("radius",) for name in HORIZON},
    "ssrt": ("radius",),
}


def draw_ao(rng, shape, bad):
    """The bilateral filter's input: accessibility in [0, 1] (0 and 1 exactly among it), or not."""
    ao = rng.choice([rng.uniform(0.0, 1.0), 0.0, 1.0], shape) if rng.random() < 0.3 else rng.uniform(0.0, 1.0, shape)
    ao[rng.random(shape) < 0.1] = 1.0
    if bad:
        spots = rng.random(shape) < rng.uniform(0.0, 1.0)
        spots.flat[rng.integers(spots.size)] = True
        ao[spots] = rng.choice([np.nan, np.inf, -np.inf, 5.0, -5.0, 1.001, -1e-3], int(spots.sum()))
    return ao.astype(_pick(rng, (F32, np.float64)))


def draw_case(method: str, index: int, seed: int = SEED) -> dict:
    """Case ``index`` of ``method``: its arguments and what is out of range in it (a set of names)."""
    rng = np.random.default_rng([seed, METHODS.index(method), index])
    shape = (int(_pick(rng, (1, 2, rng.integers(1, 25)))), int(_pick(rng, (1, 3, rng.integers(1, 25)))))
    if rng.random() < 0.15:
        shape = shape[::-1]
    targets = ["depth", "camera", "ao"] if method == "bilateral" else ["depth", "camera"]
    targets += list(PARAMETERS[method])
    wrong = _pick(rng, targets) if rng.random() < BAD_SHARE else None
    depth = draw_depth(rng, shape, wrong == "depth")
    finite = depth[np.isfinite(depth) & (depth > 0)] if depth.dtype.kind == "f" else depth[depth > 0]
    depth_scale = float(np.median(finite.astype(np.float64))) if finite.size else 1.0
    depth_scale = float(np.clip(depth_scale, *_checks.DEPTH_RANGE))
    case = dict(method=method, index=index, depth=depth, normals=draw_normals(rng, shape),
                params=_params(rng, method, depth_scale, wrong))
    if method == "bilateral":
        case["ao"] = draw_ao(rng, shape, wrong == "ao")
    else:
        case["camera"] = draw_camera(rng, shape, depth_scale, wrong == "camera")
    return case


# ---- the oracle: the documented range, restated ---------------------------------------


def _float32(array):
    with np.errstate(over="ignore"):
        return np.asarray(array).astype(F32)


def depth_out_of_range(depth) -> bool:
    """Integer maps, or a surface depth outside DEPTH_RANGE as float32 (or lost to inf/0 on the way there)."""
    if depth.dtype.kind in "iu":
        return True
    d = _float32(depth)
    with np.errstate(invalid="ignore"):
        surface = (d > 0) & (d < np.inf)
        lost = np.isfinite(depth) & (depth > 0) & ~surface
        return bool(np.any(surface & ((d < DEPTH_LO) | (d > DEPTH_HI))) or np.any(lost))


def _outside(value, bounds, *, open_low=False):
    lo, hi = bounds
    return not ((lo < value if open_low else lo <= value) and value <= hi)


def camera_out_of_range(camera: dict) -> set:
    lo, hi = _checks.FOCAL_RANGE
    bad = {name for name in ("fx", "fy") if not lo <= camera[name] <= hi}
    return bad | {name for name in ("cx", "cy") if not abs(camera[name]) <= _checks.PRINCIPAL_POINT_MAX}


def params_out_of_range(method: str, params: dict) -> set:
    checks = {
        "sigma": lambda v: v is not None and _outside(v, _checks.SIGMA_RANGE),
        "depth_tolerance": lambda v: _outside(v, _checks.TOLERANCE_RANGE),
        "max_radius_px": lambda v: _outside(v, (0.0, _checks.MAX_RADIUS_PX_MAX), open_low=True),
        "strength": lambda v: _outside(v, _checks.GAIN_RANGE),
        "intensity": lambda v: _outside(v, _checks.GAIN_RANGE),
    }
    if method == "bilateral":
        checks.update(blur_radius=lambda v: not 1 <= v <= 8, normal_power=lambda v: not 0 <= v <= 64)
    else:
        checks["radius"] = lambda v: _outside(v, _checks.RADIUS_RANGE)
        bias_range = _checks.IBAO_BIAS_RANGE if method == "ibao" else _checks.SSAO_BIAS_RANGE
        checks["bias"] = lambda v: v is not None and _outside(v, bias_range)  # None: SSAO's default
    return {name for name, value in params.items() if name in checks and checks[name](value)}


def expected_errors(case: dict) -> set:
    """The names of the case's arguments that are out of range (empty: the call must succeed)."""
    bad = params_out_of_range(case["method"], case["params"])
    if depth_out_of_range(case["depth"]):
        bad.add("depth")
    if "camera" in case:
        bad |= camera_out_of_range(case["camera"])
    if "ao" in case:
        a = _float32(case["ao"])
        with np.errstate(invalid="ignore"):
            if not np.all((a >= 0) & (a <= 1)):
                bad.add("ao")
    return bad


# ---- running and judging ----------------------------------------------------------


def run_case(case: dict) -> np.ndarray:
    method, p = case["method"], case["params"]
    if method == "bilateral":
        return ibao_cl.bilateral(case["ao"], case["depth"], normals=case["normals"], **p)
    camera = ibao_cl.Camera(**case["camera"])
    if method == "ibao":
        return ibao_cl.ibao(case["depth"], camera, normals=case["normals"], **p)
    if method in HORIZON:
        return HORIZON[method](case["depth"], camera, normals=case["normals"], **p)
    if method == "ssrt":
        return ibao_cl.ssrt(case["depth"], camera, normals=case["normals"], **p)
    return ibao_cl.ssao(case["depth"], camera, normals=case["normals"], blur=method == "ssao", **p)


def judge(case: dict) -> tuple[str, str]:
    """``("ok" | "error" | "wrong", why)`` for one case."""
    expected = expected_errors(case)
    try:
        ao = run_case(case)
    except InputError as exc:
        if not expected:
            return "wrong", f"an in-range case was refused: {exc}"
        named = any(re.match(rf"(Camera )?{name}\b", str(exc)) for name in expected)
        return ("error", "") if named else ("wrong", f"error names none of {sorted(expected)}: {exc}")
    except Exception:  # noqa: BLE001 -- every other exception is a wrong output
        return "wrong", traceback.format_exc(limit=3)
    if expected:
        return "wrong", f"accepted out-of-range {sorted(expected)}"
    return judge_output(ao, case["depth"])


def judge_output(ao: np.ndarray, depth: np.ndarray) -> tuple[str, str]:
    if ao.dtype != F32 or ao.shape != depth.shape:
        return "wrong", f"dtype {ao.dtype}, shape {ao.shape}"
    if not np.all(np.isfinite(ao)):
        return "wrong", f"{int(np.count_nonzero(~np.isfinite(ao)))} non-finite values"
    if ao.min() < 0 or ao.max() > 1:
        return "wrong", f"values from {ao.min()} to {ao.max()}"
    d = _float32(depth)
    with np.errstate(invalid="ignore"):
        empty = ~((d > 0) & (d < np.inf))
    if not np.all(ao[empty] == 1):
        return "wrong", "a pixel without a surface is not exactly 1"
    return "ok", ""


def fuzz(method: str, cases: int = CASES, seed: int = SEED) -> dict:
    """Run ``cases`` cases of ``method``; counts and the first wrong ones."""
    counts, wrong = {"ok": 0, "error": 0, "wrong": 0}, []
    for index in range(cases):
        verdict, why = judge(draw_case(method, index, seed))
        counts[verdict] += 1
        if verdict == "wrong" and len(wrong) < 10:
            wrong.append(f"draw_case({method!r}, {index}, {seed}): {why}")
    return {"method": method, "cases": cases, "seed": seed, **counts, "examples": wrong}


def _report(result: dict) -> None:
    if not REPORT:
        return
    figures = json.load(open(REPORT)) if os.path.exists(REPORT) else {}
    figures[result["method"]] = result
    with open(REPORT, "w") as f:
        json.dump(figures, f, indent=2)


@pytest.mark.parametrize("method", METHODS)
def test_fuzz(method):
    result = fuzz(method)
    _report(result)
    print(f"\n{method}: {result['cases']} cases, {result['ok']} valid outputs, {result['error']} clear errors, "
          f"{result['wrong']} wrong")
    assert result["wrong"] == 0, "\n".join(result["examples"])
    # The draw covers both sides of the range.
    assert result["ok"] > 0.3 * result["cases"] and result["error"] > 0.1 * result["cases"]


def test_the_fuzz_covers_every_registered_method():
    from ibao_cl import methods

    # A filtered method's raw pass is the same function with blur=False: ssao-raw stands for them.
    public = {m.function.__name__ for m in methods.METHODS.values()}
    assert public <= set(METHODS), sorted(public - set(METHODS))
