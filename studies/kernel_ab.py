"""Kernel files at another commit against the checkout's, in one process: device time and bits per method.

Research, not part of the package: the A/B figures of docs/PERFORMANCE.md, "Addresses first".  A kernel
change is timed best side by side on one resident frame, in interleaved rounds of one process: this
VM's speed drifts by up to 2x between processes, which is what studies/versions.py (one process per
commit) suffers from.  Variant "then" builds the named kernel files (and common.h) as they were at
COMMIT, variant "now" as they are in the checkout; the host code is the checkout's for both, so the
files must take the same arguments at both commits.  The built-in nave at 1280x720, 16 samples,
normals given; every pass of each method (its OpenCL events), medians.

Command line (from the repository root)::

    python studies/kernel_ab.py COMMIT ssao.cl,ibao.cl [--methods ssao,ibao] [--rounds 15]
"""

from __future__ import annotations

import argparse
import re
import subprocess

import numpy as np

import ibao_cl.runtime as runtime
from ibao_cl import methods, scenes
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer
from _variants import build_with, pass_ms, time_interleaved

VARIANTS = ("now", "then")


def _at_commit(commit: str, path: str) -> str:
    return subprocess.run(["git", "show", f"{commit}:{path}"], capture_output=True, text=True, check=True).stdout


def _two_sources(commit: str, files: list[str]):
    """kernel_source giving each named file both ways: the commit's under STUDY_THEN, else the checkout's."""
    header = _at_commit(commit, "kernels/common.h")
    then = {name: re.sub(r'^#include "common.h"\s*$', lambda _: header, _at_commit(commit, f"kernels/{name}"),
                         flags=re.M) for name in files}
    original = runtime.kernel_source

    def kernel_source(name: str) -> str:
        source = original(name)
        if name in then:
            source = f"#if defined(STUDY_THEN)\n{then[name]}\n#else\n{source}\n#endif\n"
        return source

    return kernel_source


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("commit")
    parser.add_argument("files", help="kernel files, comma-separated (e.g. ssao.cl,ibao.cl)")
    parser.add_argument("--methods", default="ssao,ibao", help="registry methods to time (default ssao,ibao)")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--device", default=None)
    args = parser.parse_args(argv)
    runtime.kernel_source = _two_sources(args.commit, args.files.split(","))
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, device=args.device, tag="kernel-ab")
    rt = frame.runtime
    keywords = {"radius": nave.radius, "samples": 16}
    names = args.methods.split(",")
    runs, outs = {}, {}
    for name in names:
        for variant in VARIANTS:
            def switch(variant=variant):
                build_with(rt, {"STUDY_THEN": 1} if variant == "then" else None)
            switch()
            outs[name, variant] = rt.buffer(f"kernel-ab:{name}:{variant}", frame.shape.padded_pixels * 4)
            enqueue = methods.method(name).pipeline(frame, keywords, outs[name, variant])
            enqueue()[-1].wait()  # builds, first touches
            runs[name, variant] = (switch, enqueue)
    times = time_interleaved(runs, args.rounds)
    build_with(rt)
    print(f"{rt.info.label}; nave 1280x720, 16 samples; {args.files} at {args.commit} ('then') against the "
          f"checkout ('now'); medians of {args.rounds} interleaved rounds, ms")
    print("| method | passes now | passes then | all now | all then | then / now | same bits |")
    print("|---|---|---|---:|---:|---:|---|")
    for name in names:
        now, then = (np.median([pass_ms(r) for r in times[name, v]], axis=0) for v in VARIANTS)
        same = np.array_equal(*(rt.download_image(outs[name, v], frame.shape) for v in VARIANTS))
        print(f"| {name} | {' '.join(f'{t:.2f}' for t in now)} | {' '.join(f'{t:.2f}' for t in then)} | "
              f"{now.sum():.2f} | {then.sum():.2f} | {then.sum() / now.sum():.2f} | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
