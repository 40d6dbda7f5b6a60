"""Running a bench suite: the Fig. 5 sweep, the path swings, quality, ceilings, and the machine.

Scenes, G-buffers and the reference (trimesh, Embree) are imported when a
suite runs, so that the command line can check a suite's size at once.
"""

from __future__ import annotations

import os
import platform
import subprocess
import time

from typing import Callable

import numpy as np

import ibao_cl
from ibao_cl import methods as registry
from ibao_cl.frame import DeviceFrame, upload_frame
from ibao_cl.ibao import IBAOParams, enqueue_ibao, enqueue_surfels, surfel_buffer
from ibao_cl.runtime import Runtime, get_runtime
from ibao_cl.timing import measure_interleaved, span_ms

from .ceilings import measure_ceilings
from ibao_cl.quality import pareto_front
from .suites import BASELINE, Suite


def pipeline(frame: DeviceFrame, method: str, samples: int, radius: float) -> Callable[[], list]:
    """The passes of ``method``'s library call on a resident frame: ``enqueue()`` returns their events."""
    out = frame.runtime.buffer(f"bench:{method}:out", frame.shape.padded_pixels * 4)
    return registry.method(method).pipeline(frame, {"radius": radius, "samples": samples}, out)


def machine(rt: Runtime) -> dict:
    """The device, its driver, the host and the package, as bench.json records them."""
    info = rt.info
    return {
        "device": info.name, "platform": info.platform, "platform_version": info.platform_version,
        "driver_version": info.driver_version, "device_type": info.type, "compute_units": info.compute_units,
        "clock_mhz": info.clock_mhz, "lanes": rt.lanes, "host_cpu": _host_cpu(), "os": platform.platform(),
        "python": platform.python_version(), "package_version": ibao_cl.__version__, "git_commit": _git_commit(),
        "git_dirty": _git_dirty(),
    }


def _host_cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} logical CPUs)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} logical CPUs)"


def _git_commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _git_dirty() -> bool | None:
    """Whether the checkout the bench runs from has uncommitted changes (None outside a checkout)."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def sweep(suite: Suite, rt: Runtime, gb, camera, radius: float, progress) -> list:
    """Device time of every (method, samples) point, in interleaved rounds; and the library call's wall time."""
    frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag="bench")
    points = [(m, n) for n in suite.samples for m in suite.methods]
    timings = measure_interleaved([pipeline(frame, name, n, radius) for name, n in points], repeats=suite.repeats,
                                  warmup=suite.warmup, progress=lambda: progress(1))  # a log line every tenth
    results = []
    for (name, n), timing in zip(points, timings):
        wall = _wall_ms(name, gb, camera, n, radius, rt, suite.wall_repeats)
        results.append({
            "method": name, "samples": n, "width": camera.width, "height": camera.height,
            "device_ms_median": timing.median_ms, "device_ms_min": timing.min_ms, "device_ms_max": timing.max_ms,
            "device_ms_all": list(timing.samples_ms), "wall_ms_median": float(np.median(wall)),
            "wall_ms_all": wall, "gsamples_per_s": camera.width * camera.height * n / (timing.median_ms * 1e-3) / 1e9,
        })
        progress(1)
    return results


def _wall_ms(name: str, gb, camera, samples: int, radius: float, rt: Runtime, repeats: int) -> list:
    """Milliseconds of the public library call (upload, kernels, download), after one warm call."""
    run = registry.method(name).run
    call = lambda: run(gb.depth, camera, gb.normals, radius=radius, samples=samples, device=rt)  # noqa: E731
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def path_swings(suite: Suite, rt: Runtime, scene, camera, progress) -> dict:
    """Device time per frame of each method along the scene's fly-through, and its swing.

    Every frame is uploaded first; then each round times every method on
    every frame, so that a transient disturbance of the machine spreads over
    the frames instead of inflating one of them.
    """
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.profiler.profile import swing

    poses = scene.path[:: suite.path_stride]
    pipelines = []
    for index, pose in enumerate(poses):
        gb = render_gbuffer(scene.mesh, camera, pose)
        frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag=f"bench-path-{index}")
        pipelines.append({name: pipeline(frame, name, suite.path_samples, scene.radius) for name in suite.methods})
        for pipe in pipelines[-1].values():
            span_ms(pipe())  # warm-up
        progress(1)
    times = [{name: [] for name in suite.methods} for _ in poses]
    for _ in range(suite.path_repeats):
        for frame_pipes, frame_times in zip(pipelines, times):
            for name, pipe in frame_pipes.items():
                frame_times[name].append(span_ms(pipe()))
    out = {}
    for name in suite.methods:
        frames = [{"frame": index * suite.path_stride, "device_ms_median": float(np.median(t[name])),
                   "device_ms_all": t[name]} for index, t in enumerate(times)]
        out[name] = {"samples": suite.path_samples, "frames": frames,
                     "swing": swing([f["device_ms_median"] for f in frames])}
    return out


def quality(suite: Suite, scene, rt: Runtime, cache) -> list:
    """RMSE and SSIM of every (method, samples) point against the cached ray-traced reference."""
    from ibao_cl.quality import evaluate

    evaluation = evaluate(scene, size=suite.quality_size, methods=list(suite.methods), samples=suite.samples,
                          rays=suite.quality_rays, device=rt, cache=cache, guard_band=suite.guard_band)
    return evaluation.figures


def steps(suite: Suite, path_frames: int, profile: bool) -> int:
    """The progress steps :func:`run_suite` reports: per (method, samples) point its warm-up, timed rounds and
    library calls; each path frame; the quality figures; the trace-switch check; with ``profile`` each main
    kernel's simulated path and each point's modelled traffic."""
    points = len(suite.samples) * len(suite.methods)
    mains = len(dict.fromkeys(registry.method(m).main for m in suite.methods))
    return points * (2 + suite.repeats) + path_frames + 2 + ((mains + points) if profile else 0)


def run_suite(suite: Suite, *, device=None, cache=None, profile: bool = False, progress=None) -> dict:
    """Run every part of ``suite``; returns what bench.json holds."""
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.scenes import builtin

    rt = get_runtime(device)
    scene = builtin(suite.scene) if isinstance(suite.scene, str) else suite.scene
    camera = scene.camera(*suite.size)
    report = progress or (lambda n: None)
    started = time.time()
    ceilings = measure_ceilings(rt, repeats=suite.ceiling_repeats, quick=suite.name == "quick")
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    results = sweep(suite, rt, gb, camera, scene.radius, report)
    paths = path_swings(suite, rt, scene, camera, report)
    figures = {(f["method"], f["samples"]): f for f in quality(suite, scene, rt, cache)}
    report(1)
    for r in results:
        f = figures.get((r["method"], r["samples"]))
        if f is not None:
            r.update(rmse=f["rmse"], ssim=f["ssim"], gradient_rmse=f.get("gradient_rmse"),
                     quality_size=list(suite.quality_size), quality_rays=suite.quality_rays)
        _add_ratios(r, results, ceilings)
    front = pareto_front(results, "device_ms_median", "rmse")
    for r in results:
        r["pareto"] = (r["method"], r["samples"]) in front
    trace_switch = trace_switch_ratio(rt, gb, camera, scene.radius, max(suite.repeats, 15))
    report(1)
    simulated = _simulated_path(suite, scene, device, report) if profile else None
    traffic = _modelled_traffic(suite, scene, results, device, report) if profile else None
    return {
        "suite": suite.name, "machine": machine(rt), "ceilings": ceilings,
        "parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(suite).items()},
        "scene": scene.name, "radius": scene.radius, "results": results, "path": paths,
        "simulated_path": simulated, "traffic": traffic, "trace_switch": trace_switch,
        "seconds": time.time() - started,
    }


def trace_switch_ratio(rt: Runtime, gb, camera, radius: float, repeats: int) -> dict:
    """IBAO's kernel as built (IBAO_TRACE undefined) against its source with every trace line deleted.

    The trace switch must cost nothing when off: the two builds should time
    alike (ratio ~1), as they should compile to the same code.
    Both run the launch :func:`enqueue_ibao` itself makes (its arguments and
    build options, recorded), so the comparison follows the kernel as it changes.
    """
    import re

    import pyopencl as cl

    from ibao_cl.runtime import kernel_source

    frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag="bench-trace")
    params = IBAOParams.check(radius=radius)
    surfels = surfel_buffer(frame, params, "bench-trace:surfels")
    out = rt.buffer("bench-trace:out", frame.shape.padded_pixels * 4)
    enqueue_surfels(frame, params, surfels).wait()
    built, ndrange, args = _recorded_launch(rt, "ibao", lambda: enqueue_ibao(frame, params, out, surfels=surfels,
                                                                             tile=False))
    options = built.program.get_build_info(rt.device, cl.program_build_info.OPTIONS)
    stripped = re.sub(r"^\s+TRACE_(BEGIN|FETCH)\(.*$", "", kernel_source("ibao.cl"), flags=re.M)
    program = cl.Program(rt.context, stripped).build(options=options)
    kernels = {"as built": built, "trace lines deleted": cl.Kernel(program, "ibao")}
    times = {name: [] for name in kernels}
    for name, kernel in kernels.items():  # warm-up
        span_ms([rt.run(kernel, ndrange, *args)])
    for _ in range(repeats):
        for name, kernel in kernels.items():
            times[name].append(span_ms([rt.run(kernel, ndrange, *args)]))
    medians = {name: float(np.median(t)) for name, t in times.items()}
    return {"ms": medians, "ratio": medians["as built"] / medians["trace lines deleted"], "kernel": "ibao"}


def _recorded_launch(rt: Runtime, kernel_name: str, enqueue) -> tuple:
    """``(kernel, ndrange, args)`` of the launch of ``kernel_name`` that ``enqueue()`` makes through ``rt.run``."""
    launches = []
    run = rt.run

    def recording(kernel, ndrange, *args, wait_for=None):
        launches.append((kernel, ndrange, args))
        return run(kernel, ndrange, *args, wait_for=wait_for)

    rt.run = recording  # this object only, for one call on this thread
    try:
        enqueue().wait()
    finally:
        del rt.run
    return next(launch for launch in launches if launch[0].function_name == kernel_name)


def _add_ratios(r: dict, results: list, ceilings: dict) -> None:
    base = next((b for b in results if b["method"] == BASELINE and b["samples"] == r["samples"]), None)
    r["baseline"] = BASELINE
    r["speedup_vs_baseline"] = base["device_ms_median"] / r["device_ms_median"] if base else None
    r["fraction_of_nearby_gathers"] = r["gsamples_per_s"] / ceilings["gather_nearby_gsps"]
    r["fraction_of_div_sqrt"] = (r["gsamples_per_s"] * registry.method(r["method"]).div_sqrt_per_sample
                                 / ceilings["div_sqrt_gops"])


#: The GPU model of the quality-against-traffic chart (the paper's own GPU).
TRAFFIC_PRESET = "hd3870"


def _modelled_traffic(suite: Suite, scene, results: list, device, progress) -> dict:
    """Every (method, samples) point's modelled DRAM bytes per pixel, all its passes summed
    (:func:`ibao_cl.profiler.method_traffic`), on the timed view at the timed size (at 320x180 the HD 3870's
    L2 holds every method's frame, and each pass costs its compulsory reads only); each result row gets
    ``dram_bytes_per_pixel`` and ``traffic_pareto`` (the front of RMSE against it)."""
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.profiler import method_traffic

    camera = scene.camera(*suite.size)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    passes = {}
    for r in results:
        traffic = method_traffic(r["method"], gb.depth, camera, radius=scene.radius, samples=r["samples"],
                                 preset=TRAFFIC_PRESET, normals=gb.normals, device=device)
        r["dram_bytes_per_pixel"] = traffic["dram_bytes_per_pixel"]
        passes[f"{r['method']}/{r['samples']}"] = traffic["passes"]
        progress(1)
    front = pareto_front(results, "dram_bytes_per_pixel", "rmse")
    for r in results:
        r["traffic_pareto"] = (r["method"], r["samples"]) in front
    return {"preset": TRAFFIC_PRESET, "size": list(suite.size), "passes": passes}


def _simulated_path(suite: Suite, scene, device, progress) -> dict:
    """The profiler's simulated L1 misses and DRAM bytes along the path (HD 3870 preset, 320x180)."""
    from ibao_cl.profiler import profile_path

    poses = scene.path[:: suite.path_stride]
    out = {}
    for name in dict.fromkeys(registry.method(m).main for m in suite.methods):
        prof = profile_path(name, scene, poses, size=(320, 180), preset="hd3870", samples=suite.path_samples,
                            repeats=1, device=device)
        out[name] = {"preset": "hd3870", "size": [320, 180], **prof.as_dict()}
        progress(1)
    return out
