"""Hardware gathers against per-lane loads, every method, in one process: the gather table of docs/PERFORMANCE.md.

Research, not part of the package.  Each method's passes are built twice -- with the x86 gather builtins of
kernels/common.h (``IBAO_POCL_BUILTINS=1``, what PoCL builds by default) and without them (``=0``: every
gather lane by lane) -- and timed in interleaved rounds on one resident frame (the built-in nave at
1280x720, 16 samples, normals given), medians per method.  The two builds load the same texels, so they give
the same bits (checked here too).

Command line (from the repository root)::

    python studies/gathers.py [--rounds 11]
"""

from __future__ import annotations

import argparse

import numpy as np

from ibao_cl import methods, scenes
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer
from _variants import build_with, span_ms, time_interleaved

METHODS = ("ssao-raw", "ssao", "hbao", "gtao", "vbao", "ibao")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=11)
    args = parser.parse_args(argv)
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, device="pocl", tag="gathers")
    rt = frame.runtime
    runs, outs = {}, {}
    for value in (0, 1):
        def switch(value=value):
            build_with(rt, {"IBAO_POCL_BUILTINS": value})
        switch()
        for name in METHODS:
            outs[name, value] = rt.buffer(f"gathers:{name}:{value}", frame.shape.padded_pixels * 4)
            enqueue = methods.method(name).pipeline(frame, {"radius": nave.radius, "samples": 16}, outs[name, value])
            enqueue()[-1].wait()  # builds this variant's programs, first touches
            runs[name, value] = (switch, enqueue)
    rounds = time_interleaved(runs, args.rounds)
    build_with(rt)
    times = {key: [span_ms(r) for r in per_run] for key, per_run in rounds.items()}
    print(f"{rt.info.label}; nave 1280x720, 16 samples; medians of {args.rounds} interleaved rounds")
    print("| method | per-lane loads, ms | hardware gathers, ms | × | same bits |\n|---|---:|---:|---:|---|")
    for name in METHODS:
        lane, hardware = (float(np.median(times[name, v])) for v in (0, 1))
        same = np.array_equal(*(rt.download_image(outs[name, v], frame.shape) for v in (0, 1)))
        print(f"| {name} | {lane:.2f} | {hardware:.2f} | {lane / hardware:.2f} | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
