"""The dataset suite: map_frames' throughput against the kernel-only rate of the same frames, and Dask's overhead.

    python bench/dataset.py [--frames 200] [--size 1280x720] [--method ibao] [--samples 16] [--rounds 2]
                            [--block 50] [--views 10] [--device pocl] [--dask-workers 1] [--no-dask | --dask-only]
                            [--json dataset.json]

Frames: ``--views`` views of the nave along its fly-through, rendered once and
cycled to ``--frames`` frames.  The frames are measured in blocks of
``--block``; in every block the variants run one after another on the same
frames, so that each ratio compares runs seconds apart (the machine may be
shared and noisy: the figures are medians of these paired ratios, with their
spread):

- **kernel-only**: every frame already resident on the device (uploaded
  untimed), then its normals pass and the method's passes -- device time
  from OpenCL events (the normals pass's duration plus the span of the
  method's passes, enqueued together): what the device needs per frame
  with no transfers and no host work;
- **map_frames**: wall time of ``ibao_cl.map_frames`` over the frames held
  in memory, and over the same frames in a ``.npy`` memmap (read by the
  device thread as it goes);
- **per-call loop**: the public function called frame after frame.

Then, on one ``LocalCluster`` of ``--dask-workers`` worker processes of one
thread (started and warmed once), per round and paired with the local run of
the same work: the memmapped stack as a dask array whose chunks the workers
load from the file (1 and 8 frames per chunk), through
``ibao_cl.dask.map_frames``, each frame reduced to its mean on the worker,
against ``map_frames`` on the memmap; and the file job (EXR in, EXR out)
through ``run_file_job`` against ``FileJob.run``.  Overhead per frame =
(Dask wall - local wall) / frames.

One traced ``map_frames`` run reads the OpenCL event timestamps: the kernel
queue's idle time between frames, how much of the device's span the kernels
fill, how much of the copies (on their own upload and download queues) ran
while kernels ran, and for how many frames the next frame was already
enqueued while this one's kernels ran -- the overlap of the host's work with
the device's.  Results are
checked bit for bit against the public function before the timed runs (which
only count frames).  Timings are never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

import ibao_cl
from ibao_cl import dataset, jobs, methods
from ibao_cl.frame import upload_frame


def render_frames(width: int, height: int, views: int, count: int):
    from ibao_cl import scenes

    scene = scenes.builtin("nave")
    camera = scene.camera(width, height)
    step = max(1, len(scene.path) // views)
    depths = [ibao_cl.render_gbuffer(scene.mesh, camera, pose).depth for pose in scene.path[::step][:views]]
    return scene, camera, [depths[k % len(depths)] for k in range(count)]


def kernel_only_s(rt, method: str, frames, camera, params) -> float:
    """Device seconds of the normals pass and the method's passes of every frame, each resident beforehand."""
    m = methods.method(method)
    total = 0.0
    for depth in frames:
        frame = upload_frame(depth, camera, device=rt, tag="bench-dataset:resident")
        frame.events[0].wait()
        normals = frame.events[0]
        out = rt.buffer("bench-dataset:resident:out", frame.shape.padded_pixels * 4)
        events = m.pipeline(frame, dict(params), out)()
        events[-1].wait()
        total += (normals.profile.end - normals.profile.start) + (events[-1].profile.end - events[0].profile.start)
    return total * 1e-9


def consume(iterator, expected=None) -> int:
    """Run an iterator of AO frames to its end, checking them against ``expected`` (by position)."""
    count = 0
    for k, ao in enumerate(iterator):
        if expected is not None and not np.array_equal(ao, expected[k % len(expected)]):
            raise AssertionError(f"frame {k} differs from the per-call result")
        count += 1
    return count


def timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def _overlap_ms(intervals: np.ndarray, busy: np.ndarray) -> float:
    """Total time (ms) of ``intervals`` ((n, 2) start, end) spent inside the union of the sorted, disjoint ``busy``."""
    total = 0.0
    for a, b in intervals:
        total += float(np.clip(np.minimum(busy[:, 1], b) - np.maximum(busy[:, 0], a), 0.0, None).sum())
    return total


def overlap_figures(rt, method: str, frames, camera, params) -> dict:
    """Event timestamps of a traced map_frames run: the kernel queue's idle gaps and share of the span, how much
    of the copies ran while kernels ran, and for how many frames the next one was enqueued ahead."""
    plan = dataset._plan(method, params)
    engine = dataset._Engine(dataset._frame_items(frames, camera), plan, [rt], trace=[])
    rows = []
    for r in engine.results():
        u, n, p, d = r.events["upload"], r.events["normals"][0], r.events["passes"], r.events["download"]
        rows.append((u.profile.queued, u.profile.start, u.profile.end, n.profile.start, n.profile.end,
                     p[0].profile.start, p[-1].profile.end, d.profile.start, d.profile.end))
    t = np.array(rows, dtype=np.float64) * 1e-6  # ms
    upload, normals, passes, download = (t[:, 2] - t[:, 1]), (t[:, 4] - t[:, 3]), (t[:, 6] - t[:, 5]), \
        (t[:, 8] - t[:, 7])
    kernels = normals + passes
    span = t[:, 8].max() - t[:, 1].min()
    busy = np.concatenate([t[:, 3:5], t[:, 5:7]])
    busy = busy[np.argsort(busy[:, 0])]
    copies = np.concatenate([t[:, 1:3], t[:, 7:9]])
    idle = t[1:, 3] - t[:-1, 6]  # the kernel queue: frame k's last pass -> frame k + 1's normals pass
    inside = t[:, 5] - t[:, 4]  # ... and between a frame's normals pass and its first pass
    ahead = t[1:, 0] < t[:-1, 6]  # frame k + 1's upload enqueued before frame k's passes ended
    return {
        "frames": len(rows), "kernel_ms_median": float(np.median(kernels)),
        "upload_ms_median": float(np.median(upload)), "download_ms_median": float(np.median(download)),
        "device_span_ms_per_frame": float(span / len(rows)),
        "kernels_share_of_device_span": float(kernels.sum() / span),
        "copies_share_of_device_span": float((upload.sum() + download.sum()) / span),
        "copies_share_during_kernels": float(_overlap_ms(copies, busy) / max(upload.sum() + download.sum(), 1e-12)),
        "idle_between_frames_ms_median": float(np.median(idle)), "idle_between_frames_ms_max": float(idle.max()),
        "idle_inside_frame_ms_median": float(np.median(inside)),
        "next_frame_enqueued_while_kernels_ran": float(ahead.mean()),
    }


def _load_frames(path: str, start: int, stop: int) -> np.ndarray:
    return np.array(np.load(path, mmap_mode="r")[start:stop])


def dask_stack(path: str, count: int, per_chunk: int, height: int, width: int):
    """The memmapped stack as a dask array whose chunks the workers read from the file (no data in the graph)."""
    import dask
    import dask.array as da

    blocks = [da.from_delayed(dask.delayed(_load_frames)(path, a, min(a + per_chunk, count)),
                              shape=(min(a + per_chunk, count) - a, height, width), dtype=np.float32)
              for a in range(0, count, per_chunk)]
    return da.concatenate(blocks)


def write_inputs(frames, folder: str) -> None:
    from ibao_cl.io import write_image

    os.makedirs(folder, exist_ok=True)
    for k, depth in enumerate(frames):
        write_image(os.path.join(folder, f"{k:05d}.exr"), depth)


def file_job_runs(args, camera, params, tmp: str, client) -> dict:
    """The file job on the EXR inputs: locally on the device, and on the cluster (fresh output folders)."""
    import ibao_cl.dask as idask

    inputs = os.path.join(tmp, "exr")
    spec = jobs.CameraSpec(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy)
    seconds = {}
    for label in ("file_local", "file_dask"):
        out = os.path.join(tmp, label)
        shutil.rmtree(out, ignore_errors=True)
        job = jobs.FileJob.plan([inputs], out, method=args.method, params=params, camera=spec)
        start = time.perf_counter()
        summary = job.run(args.device) if label == "file_local" else idask.run_file_job(job, client,
                                                                                         device=args.device)
        seconds[label] = time.perf_counter() - start
        if summary.written != len(job.frames) or summary.failed:
            raise AssertionError(f"{label}: {summary.lines()}")
    return seconds


def machine(rt) -> dict:
    here = os.path.dirname(os.path.abspath(__file__))

    def git(*argv):
        try:
            out = subprocess.run(["git", "-C", here, *argv], capture_output=True, text=True, timeout=5)
            return out.stdout.strip() if out.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            return None

    return {"device": rt.info.label, "driver_version": rt.info.driver_version, "cpus": os.cpu_count(),
            "python": platform.python_version(), "git_commit": git("rev-parse", "HEAD"),
            "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--method", default="ibao")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--block", type=int, default=50, help="frames per block of paired runs (default 50)")
    parser.add_argument("--views", type=int, default=10)
    parser.add_argument("--device", default="pocl")
    parser.add_argument("--dask-workers", type=int, default=1)
    parser.add_argument("--no-dask", action="store_true", help="the local part only")
    parser.add_argument("--dask-only", action="store_true", help="the Dask part only (and the traced run)")
    parser.add_argument("--json", default=None, help="write every figure and run here")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    rt = ibao_cl.get_runtime(args.device)
    scene, camera, frames = render_frames(width, height, args.views, args.frames)
    params = {"radius": scene.radius, "samples": args.samples}
    m = methods.method(args.method)
    distinct = frames[:args.views]
    expected = [m.run(d, camera, None, device=rt, **params) for d in distinct]  # also builds the programs
    count = len(frames)
    tmp = tempfile.mkdtemp(prefix="ibao-cl-bench-dataset-")
    cluster = client = None
    try:
        stack_path = os.path.join(tmp, "stack.npy")
        memmap = np.lib.format.open_memmap(stack_path, mode="w+", dtype=np.float32, shape=(count, height, width))
        for k, depth in enumerate(frames):
            memmap[k] = depth
        memmap.flush()
        del memmap

        def mapped(source):
            return ibao_cl.map_frames(source, camera, method=args.method, devices=rt, **params)

        # Bit for bit before timing: the in-memory frames and the memmap against the public function.
        consume(mapped(distinct), expected)
        consume(mapped(np.load(stack_path, mmap_mode="r")[:len(distinct)]), expected)
        blocks = [(a, min(a + args.block, count)) for a in range(0, count, args.block)]
        variants = {
            "kernel_only": lambda a, b: kernel_only_s(rt, args.method, frames[a:b], camera, params),
            "map_frames": lambda a, b: timed(lambda: consume(mapped(frames[a:b]))),
            "map_frames_memmap": lambda a, b: timed(lambda: consume(mapped(np.load(stack_path, mmap_mode="r")[a:b]))),
            "per_call_loop": lambda a, b: timed(lambda: consume(m.run(d, camera, None, device=rt, **params)
                                                                for d in frames[a:b])),
        }
        runs: dict[str, list] = {k: [] for k in variants}  # seconds per block, in order
        for round_ in range(0 if args.dask_only else args.rounds):
            for a, b in blocks:
                for key, run in variants.items():
                    runs[key].append(run(a, b))
            print(f"round {round_ + 1}/{args.rounds}: " + ", ".join(
                f"{k} {sum(v[-len(blocks):]):.2f} s" for k, v in runs.items()), file=sys.stderr, flush=True)
        overlap = overlap_figures(rt, args.method, frames, camera, params)
        dask_figures = None
        if not args.no_dask:
            from distributed import Client, LocalCluster

            write_inputs(frames, os.path.join(tmp, "exr"))
            cluster = LocalCluster(n_workers=args.dask_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0")
            client = Client(cluster)
            dask_figures = dask_rounds(args, camera, params, stack_path, count, height, width, tmp, client,
                                       mapped, expected)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)
    report = summarise(args, rt, runs, blocks, overlap, dask_figures, count, width, height)
    print_report(report)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=1)
            handle.write("\n")
    return report


def dask_rounds(args, camera, params, stack_path, count, height, width, tmp, client, mapped, expected) -> dict:
    """Seconds of each Dask run and of its local twin, paired per round."""
    import ibao_cl.dask as idask

    def dask_means(per_chunk: int, frames: int = count):
        stack = dask_stack(stack_path, frames, per_chunk, height, width)
        return idask.map_frames(stack, camera, method=args.method, device=args.device, **params).mean(
            axis=(1, 2)).compute()

    warm = dask_means(1, frames=min(4, count))  # every worker builds its runtime and programs once
    if not np.allclose(warm, [e.mean() for e in expected[:len(warm)]], rtol=1e-5, atol=0):
        raise AssertionError("the Dask results differ from the local ones")
    runs: dict[str, list] = {k: [] for k in ("map_frames_memmap", "dask_array_1", "dask_array_8", "file_local",
                                             "file_dask")}
    for round_ in range(args.rounds):
        runs["map_frames_memmap"].append(timed(lambda: consume(mapped(np.load(stack_path, mmap_mode="r")))))
        for per_chunk in (1, 8):
            runs[f"dask_array_{per_chunk}"].append(timed(lambda: dask_means(per_chunk)))
        for key, value in file_job_runs(args, camera, params, tmp, client).items():
            runs[key].append(value)
        print(f"dask round {round_ + 1}/{args.rounds}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in runs.items()),
              file=sys.stderr, flush=True)
    return runs


#: A block counts as quiet if its kernel-only rate is at least this fraction of the best block's.
QUIET = 0.9


def summarise(args, rt, runs: dict, blocks: list, overlap: dict, dask_runs: dict | None, count: int, width: int,
              height: int) -> dict:
    report = {"suite": "dataset", "method": args.method, "samples": args.samples, "size": [width, height],
              "frames": count, "views": args.views, "rounds": args.rounds, "block": args.block, "machine": machine(rt),
              "overlap": overlap}
    if runs["kernel_only"]:
        report.update(_local_figures(runs, blocks, len(runs["kernel_only"]) // len(blocks)))
    if dask_runs is not None:
        report.update(_dask_figures(args, dask_runs, count))
    return report


def _local_figures(runs: dict, blocks: list, rounds: int) -> dict:
    sizes = np.array([b - a for a, b in blocks] * rounds, dtype=np.float64)
    fps = {k: sizes / np.array(v) for k, v in runs.items()}  # frames/s of every block
    ratio = {k: 100.0 * fps[k] / fps["kernel_only"] for k in fps}  # paired with kernel-only of the same block
    # Blocks whose kernel-only rate is within 10 % of the best one ran with the machine to themselves (or nearly).
    quiet = fps["kernel_only"] >= QUIET * fps["kernel_only"].max()
    return {
        "block_seconds": runs,
        "frames_per_s": {k: float(np.median(v)) for k, v in fps.items()},
        "frames_per_s_spread": {k: [float(v.min()), float(v.max())] for k, v in fps.items()},
        "percent_of_kernel_only": {k: float(np.median(v)) for k, v in ratio.items()},
        "percent_of_kernel_only_spread": {k: [float(v.min()), float(v.max())] for k, v in ratio.items()},
        "quiet_blocks": int(quiet.sum()), "blocks": int(quiet.size),
        "quiet_frames_per_s": {k: float(np.median(v[quiet])) for k, v in fps.items()},
        "quiet_percent_of_kernel_only": {k: float(np.median(v[quiet])) for k, v in ratio.items()},
        "quiet_percent_of_kernel_only_spread": {k: [float(v[quiet].min()), float(v[quiet].max())]
                                                for k, v in ratio.items()},
    }


def _dask_figures(args, dask_runs: dict, count: int) -> dict:
    report = {}
    over = {
        "dask_array_1_frame_per_chunk": [(d - l) / count for d, l in zip(dask_runs["dask_array_1"],
                                                                         dask_runs["map_frames_memmap"])],
        "dask_array_8_frames_per_chunk": [(d - l) / count for d, l in zip(dask_runs["dask_array_8"],
                                                                          dask_runs["map_frames_memmap"])],
        "file_job": [(d - l) / count for d, l in zip(dask_runs["file_dask"], dask_runs["file_local"])],
    }
    report["dask_seconds"] = dask_runs
    report["dask_frames_per_s"] = {k: count / float(np.median(v)) for k, v in dask_runs.items()}
    report["dask_overhead_ms_per_frame"] = {k: 1e3 * float(np.median(v)) for k, v in over.items()}
    report["dask_overhead_ms_per_frame_spread"] = {k: [1e3 * min(v), 1e3 * max(v)] for k, v in over.items()}
    report["dask_workers"] = args.dask_workers
    return report


def print_report(report: dict) -> None:
    w, h = report["size"]
    print(f"{report['machine']['device']}: {report['method']}, {report['samples']} samples, {report['frames']} frames "
          f"of {w}x{h}, {report['rounds']} rounds of blocks of {report['block']} frames; medians of the blocks "
          f"(spread: min-max)")
    if "frames_per_s" in report:
        _print_local(report)
    o = report["overlap"]
    print(f"\nevents of one traced map_frames run of {o['frames']} frames: kernels fill "
          f"{100 * o['kernels_share_of_device_span']:.1f} % of the device's span ({o['device_span_ms_per_frame']:.1f} "
          f"ms/frame; kernels {o['kernel_ms_median']:.1f} ms, upload {o['upload_ms_median']:.2f} ms, download "
          f"{o['download_ms_median']:.2f} ms: copies {100 * o['copies_share_of_device_span']:.1f} %, of which "
          f"{100 * o['copies_share_during_kernels']:.0f} % ran while kernels ran); kernels idle "
          f"between frames {o['idle_between_frames_ms_median']:.3f} ms median (max "
          f"{o['idle_between_frames_ms_max']:.2f}), inside a frame {o['idle_inside_frame_ms_median']:.3f} ms; "
          f"frame k + 1 was enqueued while frame k's kernels ran for "
          f"{100 * o['next_frame_enqueued_while_kernels_ran']:.0f} % of frames")
    if "dask_overhead_ms_per_frame" in report:
        print(f"\nDask LocalCluster, {report['dask_workers']} worker process(es) of 1 thread, "
              f"{report['frames']} frames:")
        for key, value in report["dask_frames_per_s"].items():
            print(f"  {key:20} {value:9.2f} frames/s")
        for key, value in report["dask_overhead_ms_per_frame"].items():
            lo, hi = report["dask_overhead_ms_per_frame_spread"][key]
            print(f"  overhead {key:30} {value:7.1f} ms/frame ({lo:.1f} to {hi:.1f})")


def _print_local(report: dict) -> None:
    print(f"{'run':20} {'frames/s':>9} {'min-max':>13} {'% kernel-only':>14} {'min-max':>13}")
    for key, value in report["frames_per_s"].items():
        lo, hi = report["frames_per_s_spread"][key]
        plo, phi = report["percent_of_kernel_only_spread"][key]
        print(f"{key:20} {value:9.2f} {lo:6.2f}-{hi:<6.2f} {report['percent_of_kernel_only'][key]:13.1f}% "
              f"{plo:6.1f}-{phi:<6.1f}")
    print(f"the {report['quiet_blocks']} of {report['blocks']} blocks whose kernel-only rate is within 10 % of the "
          f"best (a quiet machine): " + ", ".join(
              f"{k} {report['quiet_percent_of_kernel_only'][k]:.1f} % ({lo:.1f}-{hi:.1f})"
              for k, (lo, hi) in report["quiet_percent_of_kernel_only_spread"].items() if k != "kernel_only")
          + f"; kernel-only {report['quiet_frames_per_s']['kernel_only']:.2f} frames/s")


if __name__ == "__main__":
    main()
