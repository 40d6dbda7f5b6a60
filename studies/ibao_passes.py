"""Device time of each of IBAO's passes beside SSAO + bilateral's, for variants of the surfel mip chain.

Research, not part of the package: the per-pass table of docs/PERFORMANCE.md, "The surfel mip chain".
The built-in nave at 1280x720, 16 samples, normals given, one frame resident on the device; every variant's
passes (their OpenCL events) in interleaved rounds after a warm-up; medians per pass.

Command line (from the repository root)::

    python studies/ibao_passes.py [--rounds 9] [--device pocl]
"""

from __future__ import annotations

import argparse

import numpy as np

from ibao_cl import methods, scenes
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer

VARIANTS = (
    ("SSAO + bilateral", "ssao", {}),
    ("IBAO, defaults (cap 4, 7 levels, packed surfels)", "ibao", {}),
    ("IBAO, defaults with 8-byte surfels", "ibao", {"surfel_format": "float"}),
    ("IBAO, no chain, cap 128 (the defaults before)", "ibao", {"max_radius_px": 128.0, "mip_levels": 0}),
    ("IBAO, no chain, cap 512 (the chain's region)", "ibao", {"max_radius_px": 512.0, "mip_levels": 0}),
    ("IBAO, 1 level, cap 256 (regions to 512 px)", "ibao", {"max_radius_px": 256.0, "mip_levels": 1}),
    ("IBAO, 1 level, cap 4 (regions to 8 px)", "ibao", {"max_radius_px": 4.0, "mip_levels": 1}),
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--device", default=None)
    args = parser.parse_args(argv)
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, device=args.device, tag="passes")
    runs = []
    for index, (label, name, keywords) in enumerate(VARIANTS):
        out = frame.runtime.buffer(f"passes:{index}", frame.shape.padded_pixels * 4)
        keywords = {"radius": nave.radius, "samples": 16, **keywords}
        passes = [k + (f"-{extra['mip_level']}" if extra else "") for k, extra in methods.method(name).passes_of(keywords)]
        runs.append((label, passes, methods.method(name).pipeline(frame, keywords, out)))
        runs[-1][2]()[-1].wait()  # warm-up: builds, first touches
    times = [[] for _ in runs]
    for _ in range(args.rounds):
        for per_run, (_, _, enqueue) in zip(times, runs):
            events = enqueue()
            events[-1].wait()
            per_run.append([(e.profile.end - e.profile.start) * 1e-6 for e in events])
    print(f"{frame.runtime.info.label}; nave 1280x720, 16 samples; medians of {args.rounds} interleaved rounds, ms")
    for (label, passes, _), per_run in zip(runs, times):
        medians = np.median(np.array(per_run), axis=0)
        listed = ", ".join(f"{p} {m:.2f}" for p, m in zip(passes, medians))
        print(f"{label}: all passes {medians.sum():.2f} ({listed})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
