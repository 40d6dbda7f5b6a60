"""Where the sampling passes' time goes on a CPU: each sample's texel fetch as built, from the pixel's own
texels, or not at all.

Research, not part of the package: docs/PERFORMANCE.md, "Where the sampling passes' time goes".  IBAO's
and SSAO's sampling kernels are built three ways, by text edits of their one fetch line (the per-sample
texel read of kernels/ibao.cl and kernels/ssao.cl):

* ``as built``: the package's kernel;
* ``own texel``: every sample reads the work-item's own pixels (the same instruction, a gather, over 16
  contiguous texels that stay in L1) -- every other operation of the loop is kept, the address
  arithmetic's result aside, which the compiler may then drop;
* ``no fetch``: every sample takes a constant texel instead (IBAO: depth 1, tilt 1; SSAO: depth 1).

The last two give wrong images; only their time is of interest.  ``as built - own texel`` is what the
samples' scattered addresses cost beyond the gather instruction itself (``own texel - no fetch``).  The
built-in nave at 1280x720, 16 samples, normals given, one resident frame, each variant's passes in
interleaved rounds after a warm-up, medians per pass.

Command line (from the repository root)::

    python studies/sampling_cost.py [--rounds 15] [--device pocl]
"""

from __future__ import annotations

import argparse

import numpy as np

import ibao_cl.runtime as runtime
from ibao_cl import methods, scenes
from ibao_cl.frame import upload_frame
from ibao_cl.gbuffer import render_gbuffer
from _variants import build_with, pass_ms, time_interleaved

VARIANTS = ("as built", "own texel", "no fetch")
#: Per kernel file: the fetch line as the package has it, then its replacement for variants 1 and 2.
FETCHES = {
    "ibao.cl": (
        "LOAD_SURFEL_IF(PRESELECTED(inside), BUF_MIP(level), surfels, q_index, l.index, lx, ly, d_q, a_q);",
        "LOAD_SURFEL_IF(PRESELECTED(inside), BUF_MIP(level), surfels, l.index, l.index, lx, ly, d_q, a_q);",
        "{ const vuint word_ = (vuint)0x3f800080u; d_q = packed_depth(word_); "
        "a_q = unit_footprint(d_q) * packed_tilt(word_); }",
    ),
    "ssao.cl": (
        "const vfloat d_s = LOAD_F_IF(PRESELECTED(inside), BUF_DEPTH, depth, indices[c], l.index, sx, sy);",
        "const vfloat d_s = LOAD_F_IF(PRESELECTED(inside), BUF_DEPTH, depth, l.index, l.index, sx, sy);",
        "const vfloat d_s = (vfloat)1.0f;",
    ),
}
METHODS = ("ibao", "ssao")


def _edited_source(original):
    """kernel_source with each fetch line in STUDY_FETCH branches (the line as built where it is unset)."""

    def kernel_source(name: str) -> str:
        source = original(name)
        if name in FETCHES:
            built, own, none = FETCHES[name]
            if built not in source:
                raise SystemExit(f"{name} no longer has the fetch line this study edits: {built}")
            source = source.replace(built, f"\n#if defined(STUDY_FETCH) && STUDY_FETCH == 1\n{own}\n"
                                           f"#elif defined(STUDY_FETCH) && STUDY_FETCH == 2\n{none}\n#else\n{built}\n#endif\n")
        return source

    return kernel_source


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--device", default=None)
    args = parser.parse_args(argv)
    runtime.kernel_source = _edited_source(runtime.kernel_source)
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, device=args.device, tag="sampling-cost")
    rt = frame.runtime
    keywords = {"radius": nave.radius, "samples": 16}
    runs, sampling_pass = {}, {}
    for name in METHODS:
        passes = [k + (f"-{extra['mip_level']}" if extra else "") for k, extra in methods.method(name).passes_of(keywords)]
        sampling = passes.index(name if name == "ibao" else "ssao-raw")
        for variant in range(len(VARIANTS)):
            def switch(variant=variant):
                build_with(rt, {"STUDY_FETCH": variant})
            switch()
            out = rt.buffer(f"sampling-cost:{name}:{variant}", frame.shape.padded_pixels * 4)
            enqueue = methods.method(name).pipeline(frame, keywords, out)
            enqueue()[-1].wait()  # builds, first touches
            runs[name, variant] = (switch, enqueue)
            sampling_pass[name] = sampling
    times = time_interleaved(runs, args.rounds)
    build_with(rt)
    print(f"{rt.info.label}; nave 1280x720, 16 samples; medians of {args.rounds} interleaved rounds, ms")
    print("| method | sampling pass: as built | own texel | no fetch | scattered addresses | the gather itself |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in METHODS:
        built, own, none = (float(np.median([pass_ms(r)[sampling_pass[name]] for r in times[name, v]]))
                            for v in range(3))
        print(f"| {name} | {built:.2f} | {own:.2f} | {none:.2f} | {built - own:.2f} ({(built - own) / built:.0%}) "
              f"| {own - none:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
