"""Two OpenCL implementations of one CPU side by side: every method on PoCL and on Intel's CPU runtime.

Research, not part of the package (docs/PERFORMANCE.md, "A second OpenCL implementation").  Each method's
passes run on one resident frame per runtime (the built-in nave at 1280x720, 16 samples, normals given),
in interleaved rounds -- PoCL then Intel for every method in each round -- after one warm-up run each;
device time from the profiling events, medians and spreads per method, and whether the two outputs are the
same bits.  Needs ``pip install ".[intel]"``.

Command line (from the repository root)::

    python studies/runtimes.py [--rounds 11] [--size 1280x720] [--samples 16]
"""

from __future__ import annotations

import argparse
import platform

import numpy as np

from ibao_cl import methods, scenes
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.runtime import Runtime
from ibao_cl.timing import measure_interleaved, span_ms

RUNTIMES = ("pocl", "intel")


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown CPU"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=11)
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    nave = scenes.builtin("nave")
    camera = nave.camera(width, height)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    names = [n for n, m in methods.METHODS.items() if not m.reference]
    runs, labels = {}, {}
    for device in RUNTIMES:
        rt = Runtime(device)
        labels[device] = f"{rt.info.label} (driver {rt.info.driver_version})"
        frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag=f"runtimes:{device}")
        for name in names:
            out = rt.buffer(f"runtimes:{name}", frame.shape.padded_pixels * 4)
            enqueue = methods.method(name).pipeline(frame, {"radius": nave.radius, "samples": args.samples}, out)
            span_ms(enqueue())  # builds the programs, first touches
            runs[name, device] = (enqueue, out, frame)
    order = [(name, device) for name in names for device in RUNTIMES]  # PoCL then Intel, method by method
    timings = measure_interleaved([runs[key][0] for key in order], repeats=args.rounds, warmup=0)  # warm already
    times = {key: list(timing.samples_ms) for key, timing in zip(order, timings)}
    print(f"{_cpu_name()}; nave {width}x{height}, {args.samples} samples; medians (min-max) of {args.rounds} "
          f"interleaved rounds")
    for device in RUNTIMES:
        print(f"  {device}: {labels[device]}")
    print("| method | PoCL, ms | Intel, ms | PoCL / Intel | same bits |\n|---|---:|---:|---:|---|")
    for name in names:
        cells, images = [], []
        for device in RUNTIMES:
            t = times[name, device]
            cells.append(f"{np.median(t):.2f} ({min(t):.2f}-{max(t):.2f})")
            enqueue, out, frame = runs[name, device]
            images.append(frame.runtime.download_image(out, frame.shape))
        ratio = np.median(times[name, "pocl"]) / np.median(times[name, "intel"])
        print(f"| {name} | {cells[0]} | {cells[1]} | {ratio:.2f} | {np.array_equal(*images)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
