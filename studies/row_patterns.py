"""A candidate for IBAO's coherent sampling: the 8 interleaved patterns over rows instead of a 4x4 tile.

Research, not part of the package: docs/TUNING.md, "Patterns over rows (a coherence candidate)".  The
variant gives pixel (i, j) pattern ``ROW_ORDER[i % 8]`` (every pixel of a row the same pattern, so the
16 lanes of a CPU work-item, or a GPU wavefront within one row, fetch their k-th samples side by side)
and replaces the two 5-tap de-interleaving passes by one columns pass of 9 taps (0.5, 1 x 7, 0.5: the 8
rows' patterns weigh the same).  It is installed by text edits of kernels/ibao.cl's pattern row (``l.i %
4`` -> ``l.i % 8``) and by replacing ibao_cl.ibao's table, taps and filter for this process only; then
one of the package's own commands runs:

    python studies/row_patterns.py quality --shared DIR --samples 16 --out q.json   # bench/quality_suite.py
    python studies/row_patterns.py profile --scene nave --size 1280x720 --preset ga102 --methods ibao \\
        --path-frames 0 --out DIR                                                 # python -m ibao_cl profile
    python studies/row_patterns.py time [--rounds 15]   # IBAO's passes, variant against the package's

(from the repository root; ``quality`` and ``profile`` take their commands' own options; ``profile``
traces the sampling kernel, ``--methods ibao``: the filter passes' trace layout is the package's).  Run the same
command without the variant (``bench/quality_suite.py``, ``python -m ibao_cl profile``) for the baseline.
"""

from __future__ import annotations

import importlib
import runpy
import sys

import numpy as np

import ibao_cl.runtime as runtime

#: The patterns of rows i % 8 = 0..7: the 4x4 tile's slots (ibao_cl.ibao.TILE_SLOTS) of its first two rows, in order.
ROW_ORDER = (0, 4, 1, 5, 6, 2, 7, 3)
#: Kernel text the variant edits: the sampling pass's pattern row, for lane vectors and for one lane.
PATTERN_ROWS = (
    ("(__constant const float8 *)pattern + (l.i % 4) * NS;", "(__constant const float8 *)pattern + (l.i % 8) * NS;"),
    ("pattern[(l.i % 4 * NS + k) * 8 + b], off_y = pattern[(l.i % 4 * NS + k) * 8 + 4 + b];",
     "pattern[(l.i % 8 * NS + k) * 8 + b], off_y = pattern[(l.i % 8 * NS + k) * 8 + 4 + b];"),
)


#: The variant's one filter pass: 9 taps along columns, the ends (the same pattern 8 rows apart) halved.
ROW_TAPS = (0.5,) + (1.0,) * 7 + (0.5,)
#: Whether this process's IBAO calls run the variant (switched per call by ``time``).
STATE = {"rows": False}


def install() -> None:
    """Make IBAO run the row-pattern variant wherever ``STATE["rows"]`` is set (its defaults otherwise
    unchanged).  The variant's builds carry ``STUDY_ROWS`` and its own taps, so both live side by side
    in a runtime's program cache; a pipeline reads the state at every launch."""
    ibao = importlib.import_module("ibao_cl.ibao")
    original_source, original_table = runtime.kernel_source, ibao.interleaved_table
    original_defines, original_deinterleave = ibao.IBAOParams.defines, ibao.enqueue_deinterleave

    def kernel_source(name: str) -> str:
        source = original_source(name)
        if name == "ibao.cl":
            for before, after in PATTERN_ROWS:
                if before not in source:
                    raise SystemExit(f"kernels/ibao.cl no longer has the line this study edits: {before}")
                source = source.replace(before, f"\n#if defined(STUDY_ROWS)\n{after}\n#else\n{before}\n#endif\n")
        return source

    def table(samples: int) -> np.ndarray:
        if not STATE["rows"]:
            return original_table(samples)
        chosen = ibao.interleaved_patterns(samples)[np.array([[m] * 4 for m in ROW_ORDER])]  # [row, column, k, xy]
        return np.ascontiguousarray(np.transpose(chosen, (0, 2, 3, 1)).reshape(len(ROW_ORDER), samples, 8))

    def defines(params) -> dict:
        built = original_defines(params)
        if STATE["rows"]:
            built.update(STUDY_ROWS=1, FILTER_TAPS=len(ROW_TAPS), FILTER_END_WEIGHT=ROW_TAPS[0])
        return built

    def deinterleave(frame, params, raw, out, *, wait_for=None, events=None):
        if not STATE["rows"]:
            return original_deinterleave(frame, params, raw, out, wait_for=wait_for, events=events)
        columns = ibao.enqueue_deinterleave_pass(frame, params, "columns", raw, out, wait_for=wait_for)
        if events is not None:
            events.append(columns)
        return columns

    runtime.kernel_source = kernel_source
    ibao.interleaved_table = table
    ibao.IBAOParams.defines = defines
    ibao.enqueue_deinterleave = deinterleave


def time_passes(rounds: int) -> None:
    """IBAO's passes, the package's and the variant's, beside SSAO + bilateral's, in one process
    (the built-in nave at 1280x720, 16 samples, normals given; interleaved rounds, medians)."""
    from ibao_cl import methods, scenes
    from ibao_cl.frame import upload_frame
    from ibao_cl.gbuffer import render_gbuffer
    from _variants import pass_ms, time_interleaved

    install()
    nave = scenes.builtin("nave")
    camera = nave.camera(1280, 720)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    frame = upload_frame(gb.depth, camera, gb.normals, tag="row-patterns")
    keywords = {"radius": nave.radius, "samples": 16}
    runs = {}
    for label, name, rows in (("IBAO, the package's", "ibao", False), ("IBAO, patterns over rows", "ibao", True),
                              ("SSAO + bilateral", "ssao", False)):
        def switch(rows=rows):
            STATE["rows"] = rows
        switch()
        out = frame.runtime.buffer(f"row-patterns:{len(runs)}", frame.shape.padded_pixels * 4)
        enqueue = methods.method(name).pipeline(frame, keywords, out)
        enqueue()[-1].wait()  # builds, first touches
        runs[label] = (switch, enqueue)
    times = time_interleaved(runs, rounds)
    STATE["rows"] = False
    print(f"{frame.runtime.info.label}; nave 1280x720, 16 samples; medians of {rounds} interleaved rounds, ms")
    for label, per_run in times.items():
        medians = np.median([pass_ms(r) for r in per_run], axis=0)
        print(f"{label}: all passes {medians.sum():.2f} ({' '.join(f'{m:.2f}' for m in medians)})")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("quality", "profile", "time"):
        print(__doc__)
        return 2
    command, rest = argv[0], argv[1:]
    if command == "time":
        time_passes(int(rest[rest.index("--rounds") + 1]) if "--rounds" in rest else 15)
        return 0
    install()
    STATE["rows"] = True
    if command == "quality":
        sys.argv = ["bench/quality_suite.py", *rest]
        runpy.run_path("bench/quality_suite.py", run_name="__main__")
    else:
        sys.argv = ["ibao_cl", "profile", *rest]
        runpy.run_module("ibao_cl", run_name="__main__")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
