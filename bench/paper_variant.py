"""IBAO at its defaults against the paper's own variant, beside SSAO, in one process.

    python bench/paper_variant.py [--size 1280x720] [--samples 16] [--rounds 20] [--device pocl]

Device time of each registered pipeline on the nave (OpenCL events, first
kernel start to last end), medians of interleaved rounds after warm-up, and
beside it the median of each of its passes in the order they run (IBAO: the
surfel prepass, the sampling kernel, then with the interleaved pattern the
de-interleaving rows and columns; SSAO: sampling, then the bilateral
filter).  The paper's variant is one fixed pattern, Bunnell's form factor and
a 32 px cap (:data:`PAPER`), the defaults the quality suite chose are the
library's; two more cases change one default each (the cap, the pattern), to
show what each costs.
"""

from __future__ import annotations

import argparse

import numpy as np

import ibao_cl
from ibao_cl import methods
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.ibao import PAPER_VARIANT
from ibao_cl.scenes import builtin
from ibao_cl.timing import span_ms

PAPER = PAPER_VARIANT
CASES = {"ibao (defaults)": ("ibao", {}), "ibao (paper's variant)": ("ibao", PAPER),
         "ibao (defaults, 32 px cap)": ("ibao", {"max_radius_px": 32.0}),
         "ibao (defaults, fixed pattern)": ("ibao", {"pattern": "fixed"}),
         "ssao (+ bilateral)": ("ssao", {}), "ssao-raw": ("ssao-raw", {})}


def pass_ms(events) -> list[float]:
    """Each event's own duration, ms."""
    return [(e.profile.end - e.profile.start) * 1e-6 for e in events]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--device", default="pocl")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    scene = builtin("nave")
    camera = scene.camera(width, height)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    rt = ibao_cl.get_runtime(args.device)
    frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag="paper-variant")
    pipelines = {}
    for name, (method, keywords) in CASES.items():
        out = rt.buffer(f"paper-variant:{name}", frame.shape.padded_pixels * 4)
        params = {"radius": scene.radius, "samples": args.samples, **keywords}
        pipelines[name] = methods.method(method).pipeline(frame, params, out)
        for _ in range(3):  # warm-up: builds and first touches
            span_ms(pipelines[name]())
    times = {name: [] for name in pipelines}
    passes = {name: [] for name in pipelines}
    for _ in range(args.rounds):
        for name, enqueue in pipelines.items():
            events = enqueue()
            times[name].append(span_ms(events))
            passes[name].append(pass_ms(events))
    print(f"{rt.info.label}, nave {width}x{height}, {args.samples} samples, median of {args.rounds} rounds")
    for name, t in times.items():
        each = " + ".join(f"{v:.2f}" for v in np.median(np.array(passes[name]), axis=0))
        print(f"{name:32s} {np.median(t):8.2f} ms (min {min(t):.2f}, max {max(t):.2f}); passes {each}")


if __name__ == "__main__":
    main()
