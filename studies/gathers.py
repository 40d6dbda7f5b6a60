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
from ibao_cl.runtime import Runtime

METHODS = ("ssao-raw", "ssao", "hbao", "gtao", "vbao", "ibao")


def _with_builtins(rt: Runtime, value: int) -> None:
    """Make ``rt`` build and look up every program with ``IBAO_POCL_BUILTINS=value`` (this object only).

    A pipeline looks its kernels up at every launch, so the switch must be set before each call of a
    variant's pipeline, not only while it is built: timed with the class's options restored, every
    variant would run the default build.
    """
    build_options = Runtime.build_options.__get__(rt)
    rt.build_options = lambda defines: build_options({**defines, "IBAO_POCL_BUILTINS": value})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=11)
    args = parser.parse_args(argv)
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, device="pocl", tag="gathers")
    rt = frame.runtime
    runs = {}
    for value in (0, 1):
        _with_builtins(rt, value)
        for name in METHODS:
            out = rt.buffer(f"gathers:{name}:{value}", frame.shape.padded_pixels * 4)
            enqueue = methods.method(name).pipeline(frame, {"radius": nave.radius, "samples": 16}, out)
            enqueue()[-1].wait()  # builds this variant's programs, first touches
            runs[name, value] = (enqueue, out)
    times = {key: [] for key in runs}
    for _ in range(args.rounds):
        for key, (enqueue, _) in runs.items():
            _with_builtins(rt, key[1])
            events = enqueue()
            events[-1].wait()
            times[key].append((events[-1].profile.end - events[0].profile.start) * 1e-6)
    del rt.build_options
    print(f"{rt.info.label}; nave 1280x720, 16 samples; medians of {args.rounds} interleaved rounds")
    print("| method | per-lane loads, ms | hardware gathers, ms | × | same bits |\n|---|---:|---:|---:|---|")
    for name in METHODS:
        lane, hardware = (float(np.median(times[name, v])) for v in (0, 1))
        same = np.array_equal(*(rt.download_image(runs[name, v][1], frame.shape) for v in (0, 1)))
        print(f"| {name} | {lane:.2f} | {hardware:.2f} | {lane / hardware:.2f} | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
