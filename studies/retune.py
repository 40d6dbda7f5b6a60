"""Re-tune every method's contrast and falloff on the quality suite's tuning split; report per view held out.

Research, not part of the package: the tables of docs/TUNING.md, "Re-tuning on furnished rooms".

Every search starts from the library's defaults as they are (docs/TUNING.md's table: those of commit
2d66807, before the adopted changes).  The cases are the quality suite's (``bench/quality_suite.py``): 320x180, 1024-ray references, R = 0.5 and
1 m, normals given.  For each method a coordinate-wise search (studies/tune.py's ``coordinate_search``:
sweep one parameter over its grid with the others fixed, keep the best, repeat until a pass changes
nothing; ties go to the earlier grid value) starts from the library's defaults and minimises the mean RMSE
over the *tuning* split at 16 samples, both radii counted (each scene once, its views averaged).  The
evaluation split never enters the search; it is scored for the defaults and the tuned setting, per view.

What is searched (every value a keyword of the library function; thickness as a fraction of R):

* SSAO (+ bilateral): ``intensity``, ``power``;
* HBAO (+ bilateral): ``strength``, ``power``, ``falloff``, ``bias``;
* GTAO (+ bilateral): ``power``, ``falloff`` (the recorded run also searched XeGTAO's thin-occluder
  term, since removed: docs/TUNING.md, "Kernel switches removed");
* VBAO (+ bilateral): ``power``, ``falloff``, the thickness ``thickness / R``;
* IBAO: ``strength``, ``power``, ``bias``.

Command line (from the repository root)::

    python studies/retune.py --shared DIR [--methods ssao,hbao,...] [--out retune.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import ibao_cl
from ibao_cl.bench import quality_suite as qs
from ibao_cl.vbao import THICKNESS_FRACTION

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tune import TUNE_SAMPLES, Objective, coordinate_search, score, signature_defaults  # noqa: E402  (studies/ is not a package)

def vbao_thickness_fraction(depth, camera, normals, *, radius, samples, device=None, thickness_fraction,
                            **params):
    """``ibao_cl.vbao`` with its thickness given as a fraction of the radius."""
    return ibao_cl.vbao(depth, camera, normals=normals, radius=radius, samples=samples, device=device,
                        thickness=thickness_fraction * radius, **params)


#: Per method: what the suite runs, the grid, and the starting point (the library's defaults).
GRIDS = {
    "ssao": ("ssao", {"intensity": (0.5, 0.625, 0.75, 0.875, 1.0, 1.25), "power": (2.0, 2.5, 2.875, 3.25, 3.75, 4.5)}),
    "hbao": ("hbao", {"strength": (0.7, 0.85, 1.0, 1.15), "power": (1.0, 1.25, 1.375, 1.5, 1.75, 2.0),
                      "falloff": (0.01, 0.02, 0.05, 0.1), "bias": (0.02, 0.05, 0.1)}),
    "gtao": ("gtao", {"power": (1.0, 1.15, 1.3, 1.5, 1.75, 2.0), "falloff": (0.02, 0.05, 0.1, 0.2)}),
    "vbao": (vbao_thickness_fraction, {"power": (1.0, 1.2, 1.4, 1.6, 1.8, 2.0), "falloff": (0.02, 0.05, 0.1, 0.2),
                                       "thickness_fraction": (0.1, 0.25, 0.5, 0.75, 1.0)}),
    "ibao": ("ibao", {"strength": (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9),
                      "power": (1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 3.0, 3.5), "bias": (0.05, 0.1, 0.15, 0.2)}),
}


def start_of(name: str) -> dict:
    """The library's defaults of the parameters searched for ``name`` (VBAO's thickness as a fraction of R)."""
    names = [k for k in GRIDS[name][1] if k != "thickness_fraction"]
    start = signature_defaults(getattr(ibao_cl, name), names)
    if name == "vbao":
        start["thickness_fraction"] = THICKNESS_FRACTION
    return start


def view_line(rows, radius: float) -> str:
    """``scene/view r / RMSE / bias`` of every row at ``radius``."""
    return "; ".join(f"{r['scene']}/{r['view']} {r['r']:.3f} / {r['rmse']:.3f} / {r['bias']:+.3f}"
                     for r in rows if r["radius"] == radius)


def study(name: str, tune_cases, eval_cases, *, device=None, log=print) -> dict:
    method, grid = GRIDS[name]
    start = start_of(name)
    started = time.perf_counter()
    objective = Objective(method, tune_cases, device)  # both radii: the cases hold R = 0.5 and 1
    best, lines = coordinate_search(objective, start, grid)
    out = {"start": start, "best": best, "grid": grid, "lines": lines, "evaluations": objective.log}
    for label, params in (("default", start), ("tuned", best)):
        tune_rows, eval_rows = (score(method, params, cases, (TUNE_SAMPLES,), device)
                                for cases in (tune_cases, eval_cases))
        out[label] = {"tune": qs.scene_mean(tune_rows), "eval": qs.scene_mean(eval_rows), "eval_rows": eval_rows,
                      "tune_rows": tune_rows}
        for radius in qs.RADII:
            log(f"  {name} {label} eval R={radius:g}: {view_line(eval_rows, radius)}")
    log(f"{name}: {start} -> {best}; tune RMSE {out['default']['tune']['rmse']:.4f} -> "
        f"{out['tuned']['tune']['rmse']:.4f}, eval {out['default']['eval']['rmse']:.4f} -> "
        f"{out['tuned']['eval']['rmse']:.4f} (r {out['default']['eval']['r']:.3f} -> {out['tuned']['eval']['r']:.3f}, "
        f"bias {out['default']['eval']['bias']:+.3f} -> {out['tuned']['eval']['bias']:+.3f}); "
        f"{len(objective.log)} settings, {time.perf_counter() - started:.0f} s", flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    qs.input_arguments(parser)
    parser.add_argument("--methods", default=",".join(GRIDS), help="comma-separated (default: all five)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file of every figure")
    args = parser.parse_args(argv)
    cases = qs.build_cases(qs.scenes(args.scenes, shared=args.shared), size=args.size, radii=qs.RADII,
                           rays=args.rays, cache=args.cache, log=print, guard_band=args.guard_band)
    tune_cases = [c for c in cases if c.split == "tune"]
    eval_cases = [c for c in cases if c.split == "eval"]
    results = {name: study(name, tune_cases, eval_cases, device=args.device) for name in args.methods.split(",")}
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
