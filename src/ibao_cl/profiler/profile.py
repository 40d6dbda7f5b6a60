"""``profile`` and ``profile_path``: traces, cache reports and measured kernel times of the methods.

:func:`profile` traces one kernel on one depth map and replays the trace
through a cache preset (:func:`build_report`).  :func:`profile_path` does so
for every pose of a fly-through, next to the kernel's real device time on the
current OpenCL device, to put the paper's "performance swings" (section IV)
beside the misses that cause them.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from .. import methods as registry
from .._checks import depth_image, integer
from ..memory import check_memory
from ..errors import InputError, InputTypeError
from ..frame import DeviceFrame, upload_frame
from ..timing import Timing, span_ms
from .report import build_report
from .trace import trace_kernel

#: Host bytes per trace slot while profiling (the slots, their device copy and
#: download, the decoded rows and the cache replay): 62-95 B measured on nave.
BYTES_PER_TRACE_SLOT = 112


@dataclass
class Profile:
    """A traced launch of one method and its cache report.

    ``trace`` is the structured fetch trace (fields item, fetch, x, y,
    buffer: 0 depth, 1 normals, 2 AO) and ``report`` the JSON-serialisable
    dict of :func:`ibao_cl.profiler.build_report` plus ``method`` and
    ``params``.  ``output`` is the method's AO (bit-identical to the
    untraced call).
    """

    method: str
    trace: np.ndarray
    report: dict
    output: np.ndarray


def profile(method: str, depth, camera, *, preset="hd3870", local_size=(8, 8), normals=None, depth_bins=8,
            reuse: bool = True, device=None, **method_params) -> Profile:
    """Trace ``method`` on a depth map and replay its fetches through a GPU cache model.

    Parameters
    ----------
    method : str
        The kernel to trace, by its registry name (:data:`ibao_cl.methods.KERNELS`:
        "ssao-raw" is SSAO's sampling pass, "bilateral" its filter, "ibao"
        IBAO's main kernel after its surfel prepass, "ibao-tiled" the same
        with its local-memory tile, whose global reads are the tile's;
        "ibao-surfels", "normals", ...).  A method name such as "ssao" (a
        pipeline of several kernels) is refused with its kernels listed.
    depth, camera, normals :
        As for :func:`ibao_cl.ibao`.
    preset : str or Preset
        Cache hierarchy and issue order (``ibao_cl.profiler.PRESETS``).
    local_size : (int, int)
        Work-group size of the modelled dispatch, in pixels.
    depth_bins : int
        Log-spaced view-depth bins of the report.
    reuse : bool
        Include the exact reuse-distance histogram (the slowest part).
    method_params :
        The method's own parameters (``radius``, ``samples``, ...).
    """
    kernel = registry.kernel(method).name
    local_size = check_local_size(local_size, device)
    height, width = depth_image(depth).shape
    check_memory(f"profiling {method} at {width}x{height}",
                 profile_bytes(method, width, height, local_size=local_size, **method_params))
    run = trace_kernel(kernel, depth, camera, normals=normals, local_size=local_size, device=device, **method_params)
    report = build_report(run.trace, depth, local_size=run.local_size, preset=preset, global_size=run.global_size,
                          depth_bins=depth_bins, reuse=reuse, texel_bytes=run.texel_bytes)
    report["method"] = method
    report["params"] = {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v))
                        for k, v in method_params.items()}
    return Profile(method, run.trace, report, run.output)


def method_traffic(method: str, depth, camera, *, radius: float = 1.0, samples: int = 16, preset="hd3870",
                   normals=None, local_size=(8, 8), device=None, **keywords) -> dict:
    """Modelled memory traffic of every pass a call of ``method`` runs.

    ``method`` is a method of the registry (``"ssao"``: SSAO's pass and its
    bilateral filter; ``"ibao"``: the surfels, each level of the surfel mip
    chain, the sampling pass and the de-interleaving passes).  Each pass is
    traced and replayed cold through ``preset`` on its own, as :func:`profile`
    does; the method's DRAM bytes per pixel are their sum.  ``keywords`` go to
    every pass, so they must be ones each pass takes: IBAO's own (every IBAO
    pass takes them all); for the filtered methods, none beyond ``radius`` and
    ``samples`` (the defaults).

    Returns a dict: ``method``, ``preset``, ``samples``, ``radius``,
    ``dram_bytes_per_pixel`` (the sum) and ``passes``, one dict per pass
    (``kernel``, its extra keywords, ``dram_bytes_per_pixel``, ``lines_per_request``,
    ``l1_hit_rate``).
    """
    passes = []
    keywords = {"radius": radius, "samples": samples, **keywords}
    for kernel, extra in registry.method(method).passes_of(keywords):
        overall = profile(kernel, depth, camera, preset=preset, normals=normals, local_size=local_size, depth_bins=1,
                          reuse=False, device=device, **keywords, **extra).report["overall"]
        passes.append({"kernel": kernel, **extra, **{k: overall[k] for k in TRAFFIC_FIGURES}})
    name = preset if isinstance(preset, str) else preset.name
    return {"method": method, "preset": name, "samples": samples, "radius": radius,
            "dram_bytes_per_pixel": float(sum(p["dram_bytes_per_pixel"] for p in passes)), "passes": passes}


#: What :func:`method_traffic` keeps of each pass's report.
TRAFFIC_FIGURES = ("dram_bytes_per_pixel", "lines_per_request", "l1_hit_rate")


@dataclass
class PathProfile:
    """Per-frame measured time and simulated misses of one method along a fly-through."""

    method: str
    frames: list = field(default_factory=list)  #: one dict per pose
    swing: dict = field(default_factory=dict)  #: max/min and max/median per quantity

    def as_dict(self) -> dict:
        return {"method": self.method, "frames": self.frames, "swing": self.swing}


def profile_path(method: str, scene, path=None, *, size=(320, 180), preset="hd3870", local_size=(8, 8),
                 repeats: int = 5, device=None, progress=None, **method_params) -> PathProfile:
    """Kernel time and simulated cache misses of ``method`` at every pose of a path.

    Parameters
    ----------
    method : str
        As for :func:`profile`.
    scene : Scene or str
        A :class:`ibao_cl.scenes.Scene` or the name of a built-in one.
    path : list of (4, 4) arrays, optional
        World-to-view poses (default ``scene.path``).
    size : (int, int)
        Width and height in pixels.
    repeats : int
        Timed runs per frame, in rounds across all frames after one warm-up
        each (so a transient stall spreads over the frames); the median is
        reported.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame.

    Returns
    -------
    PathProfile
        ``frames[k]`` holds ``kernel_ms`` (median, min, max of the device
        time of the untraced kernel on ``device``), ``l1_misses`` and
        ``dram_bytes`` (simulated for ``preset``), ``fetches`` and
        ``mean_depth``; ``swing`` holds ``max/min`` and ``max/median`` of
        each over the path.
    """
    from ..gbuffer import render_gbuffer
    from ..scenes import builtin

    repeats = integer("repeats", repeats, 1, 1_000_000)
    local_size = check_local_size(local_size, device)
    scene = builtin(scene) if isinstance(scene, str) else scene
    poses = scene.path if path is None else list(path)
    if not poses:
        raise InputError("path must hold at least one pose")
    camera = scene.camera(*size)
    params = {"radius": scene.radius, **method_params}
    result = PathProfile(method)
    views, timers = [], []
    for index, pose in enumerate(poses):  # every frame on the device first ...
        gb = render_gbuffer(scene.mesh, camera, pose)
        views.append(gb)
        timers.append(kernel_timer(method, gb.depth, camera, normals=gb.normals, device=device,
                                   tag=f"path-{index}", **params))
    times = [[] for _ in poses]
    for _ in range(repeats):  # ... then timed in rounds across the frames
        for timer, frame_times in zip(timers, times):
            frame_times.append(timer())
    for index, (gb, frame_times) in enumerate(zip(views, times)):
        prof = profile(method, gb.depth, camera, normals=gb.normals, preset=preset, local_size=local_size,
                       reuse=False, device=device, **params)
        overall = prof.report["overall"]
        misses = overall["fetches"] * (1.0 - (overall["l1_hit_rate"] or 0.0))
        valid = np.isfinite(gb.depth)
        result.frames.append({
            "frame": index, "kernel_ms": Timing(tuple(frame_times)).as_dict(), "l1_misses": misses,
            "dram_bytes": overall["dram_bytes"], "fetches": overall["fetches"],
            "mean_depth": float(gb.depth[valid].mean()) if valid.any() else None,
        })
        if progress is not None:
            progress(index + 1, len(poses))
    result.swing = {
        "kernel_ms": swing([f["kernel_ms"]["median_ms"] for f in result.frames]),
        "l1_misses": swing([f["l1_misses"] for f in result.frames]),
        "dram_bytes": swing([f["dram_bytes"] for f in result.frames]),
    }
    return result


def swing(values) -> dict:
    """``max/min`` and ``max/median`` of positive values (None where undefined)."""
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0 or v.min() <= 0:
        return {"max_over_min": None, "max_over_median": None}
    return {"max_over_min": float(v.max() / v.min()), "max_over_median": float(v.max() / np.median(v))}


def kernel_timer(method: str, depth, camera, *, normals=None, device=None, tag: str = "timing", **method_params):
    """A function that runs ``method``'s untraced kernel once and returns its device milliseconds.

    Only that kernel is timed: what it reads besides depth and normals (IBAO's
    surfels, the bilateral filter's SSAO input) is prepared once here, and a
    warm-up run is made.
    """
    spec = registry.kernel(method)
    frame = upload_frame(depth, camera, None if spec.reconstructs_normals else normals, device=device,
                         lanes=spec.lanes, tag=tag)
    out = frame.runtime.buffer(f"{tag}:out", frame.shape.padded_pixels * 8)
    params = spec.check(method_params)
    state, ready = spec.prepare(frame, params, None)
    span_ms([spec.enqueue(frame, params, state, out, None, ready)])  # warm-up: builds, first-touch costs
    return lambda: span_ms([spec.enqueue(frame, params, state, out, None, [])])


def check_local_size(local_size, device=None) -> tuple[int, int]:
    """``local_size`` as a pair of positive ints whose product the device's work-groups can hold."""
    from ..runtime import get_runtime

    pair = tuple(local_size) if isinstance(local_size, (tuple, list)) else None
    if pair is None or len(pair) != 2 or not all(_is_int(v) for v in pair):
        raise InputTypeError(f"local_size must be a pair of integers (lx, ly), got {local_size!r}")
    lx, ly = (int(v) for v in pair)
    if lx < 1 or ly < 1:
        raise InputError(f"local_size must be positive, got {local_size!r}")
    device_info = get_runtime(device).device
    limit, (max_x, max_y) = device_info.max_work_group_size, device_info.max_work_item_sizes[:2]
    if lx * ly > limit or lx > max_x or ly > max_y:
        raise InputError(f"local_size {(lx, ly)} makes work-groups of {lx * ly} work-items; the device allows "
                         f"at most {limit} (and at most {max_x} x {max_y} per dimension)")
    return lx, ly


def profile_bytes(method: str, width: int, height: int, *, local_size=(8, 8), device=None, **method_params) -> int:
    """Peak host memory of :func:`profile` on a ``width`` x ``height`` depth map, in bytes (an upper bound).

    The trace has one slot per fetch a work-item may make (the kernel's
    registered stride), for every work-item of the traced launch.
    """
    from ..camera import Camera
    from ..runtime import get_runtime

    spec = registry.kernel(method)
    rt = get_runtime(device)
    shape = rt.launch_shape(width, height, lanes=1, local_size=tuple(local_size))
    frame = DeviceFrame(rt, Camera.from_fov(int(width), int(height), 60.0), shape, None, None, [])
    return shape.padded_pixels * spec.stride(frame, spec.check(method_params)) * BYTES_PER_TRACE_SLOT


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)
