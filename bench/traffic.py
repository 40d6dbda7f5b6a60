"""Modelled memory traffic of whole methods at 1280x720: every pass of each method, each replayed cold.

For each view (the package's nave, and Sponza's arcade from the quality suite when ``--shared`` holds
``scenes/sponza.obj.zip``) and each cache model, per method: the DRAM bytes per pixel of all its passes
(:func:`ibao_cl.profiler.method_traffic`), then of its sampling pass alone, its lines per request, and
the sampling pass's DRAM bytes per pixel in the nearest and the farthest view-depth bin (8 log-spaced
bins, as ``python -m ibao_cl profile`` reports them).  The methods run at their defaults, 16 samples,
normals given; ``ibao (8-byte surfels)`` is the defaults with ``surfel_format="float"``, ``ibao (paper)``
:data:`ibao_cl.ibao.PAPER_VARIANT`.

Command line (from the repository root)::

    python bench/traffic.py [--shared DIR] [--size 1280x720] [--presets hd3870,ga102] [--out traffic.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ibao_cl import methods, scenes
from ibao_cl.bench import quality_suite as qs
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.ibao import PAPER_VARIANT
from ibao_cl.profiler import method_traffic, profile

#: What is compared: (label, method, keywords).
ROWS = (("ssao + bilateral", "ssao", {}), ("hbao + bilateral", "hbao", {}), ("gtao + bilateral", "gtao", {}),
        ("vbao + bilateral", "vbao", {}), ("ibao", "ibao", {}), ("ibao (8-byte surfels)", "ibao", {"surfel_format": "float"}),
        ("ibao (paper)", "ibao", PAPER_VARIANT))
SAMPLES = 16


def views(size, shared) -> list:
    """(name, depth, normals, camera, radius) of the nave's default view and, with the meshes, Sponza's mid view."""
    nave = scenes.builtin("nave")
    camera = nave.camera(*size)
    gb = render_gbuffer(nave.mesh, camera, nave.pose)
    out = [("nave", gb.depth, gb.normals, camera, nave.radius)]
    for sponza in qs.scenes(["sponza"], shared=shared, log=print):  # none without the mesh (a message says so)
        camera = sponza.camera(size)
        view = next(v for v in sponza.views if v.name == "mid")
        gb = render_gbuffer(sponza.mesh, camera, view.matrix())
        out.append(("sponza-mid", gb.depth, gb.normals, camera, 1.0))
    return out


def measure(view, preset: str) -> list:
    name, depth, normals, camera, radius = view
    rows = []
    for label, method, keywords in ROWS:
        traffic = method_traffic(method, depth, camera, radius=radius, samples=SAMPLES, preset=preset,
                                 normals=normals, **keywords)
        main = methods.method(method).main
        report = profile(main, depth, camera, preset=preset, normals=normals, radius=radius, samples=SAMPLES,
                         reuse=False, **keywords).report
        bins = [b for b in report["by_depth"] if b["pixels"]]
        rows.append({"view": name, "preset": preset, "method": label, "total": traffic["dram_bytes_per_pixel"],
                     "sampling": report["overall"]["dram_bytes_per_pixel"],
                     "lines_per_request": report["overall"]["lines_per_request"],
                     "nearest": bins[0]["dram_bytes_per_pixel"], "farthest": bins[-1]["dram_bytes_per_pixel"],
                     "passes": traffic["passes"]})
        print(f"{name:10s} {preset:7s} {label:17s} all passes {rows[-1]['total']:6.1f} B/px, sampling pass "
              f"{rows[-1]['sampling']:6.1f} B/px, {rows[-1]['lines_per_request']:5.1f} lines/request, nearest / "
              f"farthest bin {rows[-1]['nearest']:6.1f} / {rows[-1]['farthest']:5.1f} B/px", flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", default=None, help="folder whose scenes/ holds sponza.obj.zip (optional)")
    parser.add_argument("--size", default="1280x720", help="WxH (default 1280x720)")
    parser.add_argument("--presets", default="hd3870,ga102", help="cache models, comma-separated")
    parser.add_argument("--out", default=None, help="JSON file of every row")
    args = parser.parse_args(argv)
    size = qs.parse_size(args.size)
    rows = [row for view in views(size, args.shared) for preset in args.presets.split(",")
            for row in measure(view, preset)]
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
