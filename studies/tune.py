"""Tune SSAO's and IBAO's parameters on the quality suite's tuning scenes; report them on its evaluation scenes.

What it measures
----------------
The cases are those of the quality suite (``bench/quality_suite.py``,
installed as ``ibao_cl.bench.quality_suite``): the procedural scenes and
Sponza (the *tuning* scenes) and the Stanford bunny and dragon in a room (the
*evaluation* scenes), three views per real scene, at 320x180 against cached
1024-ray references, at the tune radius (``--radius``, 1 m) and the check
radii (``--check`` multiples of it, default 0.5x).

For each method a coordinate-wise search (sweep one parameter over its grid
with the others fixed, keep the best value, repeat until a pass changes
nothing; ties go to the earlier grid value) starting from the library's
current defaults minimises the mean RMSE over the *tuning* scenes (views
averaged within a scene, each scene counted once) at the tune radius and 16
samples.  The evaluation scenes never enter the search:

* SSAO, blurred (``ibao_cl.ssao``): ``intensity``, ``bias`` (as a fraction
  of the radius), ``blur_radius``, ``depth_tolerance``;
* IBAO (``ibao_cl.ibao``, the OpenCL kernel): ``strength`` and ``bias``.
  (The emitter terms and the summed combine it once searched as well lost
  to the solid emitter and the product and were removed from the kernel.)  Only ``ibao()``'s
  keyword parameters are searched: the kernel's compile-time constants
  (receiver gain, minimum view cosine, fade width) are fixed at build time.

The defaults and the tuned settings (and the raw SSAO pass at its defaults)
are then scored on every case at 8, 16 and 32 samples: r, RMSE, SSIM,
gradient RMSE, noise and bias (method - reference; > 0 = too bright), each
set summarised apart.  The gain (SSAO ``intensity``, IBAO ``strength``) is
also re-tuned alone per sample count on the tuning scenes.  Markdown tables
go to stdout, every number to ``--out`` (JSON); ``--png DIR`` also writes one
comparison image per case.  The run is deterministic (fixed seeds, grids and
search order).  Nothing here changes the library's defaults: it measures.

Command line (from the repository root; the real scenes need ``--shared DIR``
or ``$IBAO_CL_SHARED``, a folder whose ``scenes/`` holds the meshes (see
bench/quality_suite.py), and are skipped with a message without it)::

    export POCL_CACHE_DIR=/tmp/pocl-tune
    python studies/tune.py [--shared DIR] [--cache DIR] [--out out/tune.json] [--png DIR]
                         [--radius 1] [--check 0.5 ...] [--size 320x180] [--rays 1024]
                         [--scenes nave,sponza,...] [--device pocl]
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path

from ibao_cl import Runtime
from ibao_cl.bench import quality_suite as qs
from ibao_cl.ibao import ibao
from ibao_cl.ssao import BIAS_FRACTION, ssao

ROOT = Path(__file__).resolve().parents[1]
TUNE_SAMPLES = 16
SAMPLE_COUNTS = (8, 16, 32)
MAX_PASSES = 4
TABLE_FIGURES = ("r", "rmse", "ssim", "gradient_rmse", "noise", "bias")
HEADS = {"r": "r", "rmse": "RMSE", "ssim": "SSIM", "gradient_rmse": "grad RMSE", "noise": "noise", "bias": "bias"}


def signature_defaults(function, names) -> dict:
    """The default values of ``function``'s keyword parameters ``names``."""
    parameters = inspect.signature(function).parameters
    return {name: parameters[name].default for name in names}


#: The library's current defaults: every search starts there, and "default" in the tables means them.
SSAO_DEFAULT = {**signature_defaults(ssao, ("intensity",)), "bias": BIAS_FRACTION,
                **signature_defaults(ssao, ("blur_radius", "depth_tolerance"))}
SSAO_GRID = {
    "intensity": (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0),
    "bias": (0.0, 0.005, 0.01, 0.025, 0.05, 0.075, 0.1),  # fraction of the radius
    "blur_radius": (1, 2, 3, 4),
    "depth_tolerance": (0.05, 0.1, 0.2, 0.3),
}
IBAO_DEFAULT = signature_defaults(ibao, ("strength", "bias", "mip_levels"))
IBAO_GRID = {
    "strength": (0.5, 0.75, 0.875, 1.0, 1.125, 1.25, 1.5, 2.0, 2.5, 3.0),
    "bias": (0.0, 0.05, 0.1, 0.15, 0.2, 0.3),
}
#: The parameter of each method that scales its occlusion, re-tuned alone per sample count.
GAIN = {"ssao": "intensity", "ibao": "strength"}


# --------------------------------------------------------------------------- the methods


def ssao_fractional_bias(depth, camera, normals, *, radius, samples, device=None, bias, **params):
    """Blurred ``ibao_cl.ssao`` with ``bias`` given as a fraction of the radius."""
    return ssao(depth, camera, normals=normals, radius=radius, samples=samples, device=device,
                bias=bias * radius, **params)


#: What the suite runs for each tuned method (a callable, or a name of ibao_cl.methods.METHODS).
METHODS = {"ssao": ssao_fractional_bias, "ibao": "ibao"}


def score(method, params: dict, cases, samples, runtime) -> list[dict]:
    """Rows of ``method`` (a key of :data:`METHODS`, else anything the suite runs: a registry name or a
    callable) with ``params`` on ``cases``."""
    label = method if isinstance(method, str) else method.__name__
    return qs.score(METHODS.get(method, method), cases, samples=samples, device=runtime, params=params, name=label)


class Objective:
    """Mean RMSE over ``cases`` (the tuning cases) at 16 samples, memoised; logs every setting."""

    def __init__(self, method, cases, runtime):
        self.method, self.cases, self.runtime = method, cases, runtime
        self.memo: dict[tuple, dict] = {}
        self.log: list[dict] = []

    def figures(self, params: dict) -> dict:
        key = tuple(sorted(params.items()))
        if key not in self.memo:
            rows = score(self.method, params, self.cases, (TUNE_SAMPLES,), self.runtime)
            self.memo[key] = qs.scene_mean(rows)
            self.log.append({"params": params, "mean": self.memo[key]})
        return self.memo[key]

    def __call__(self, params: dict) -> float:
        return self.figures(params)["rmse"]


def coordinate_search(objective: Objective, start: dict, grid: dict) -> tuple[dict, dict]:
    """Coordinate-wise minimum of ``objective`` over ``grid`` from ``start``.

    Returns the best setting and, per parameter, the mean figures along its
    grid line through that setting (the sensitivity of the optimum).
    """
    best = dict(start)
    for _ in range(MAX_PASSES):
        before = dict(best)
        for name, values in grid.items():
            best[name] = min(values, key=lambda v: (objective({**best, name: v}), values.index(v)))
        if best == before:
            break
    lines = {name: {str(v): objective.figures({**best, name: v}) for v in values} for name, values in grid.items()}
    return best, lines


# --------------------------------------------------------------------------- the study


def sets(rows) -> dict:
    """The rows summarised per set: ``{"tune"|"eval": {radius: {samples: figures}}}`` of one method."""
    out = {}
    for which, summary in (("tune", qs.tuning_figures(rows)), ("eval", qs.evaluation_figures(rows))):
        out[which] = next(iter(summary.values()), {})
    return out


def evaluate(method: str, params: dict, cases, runtime) -> dict:
    """Figures of one setting on every case and sample count: per-view rows and per-set means."""
    rows = score(method, params, cases, SAMPLE_COUNTS, runtime)
    return {"params": params, "rows": rows, "sets": sets(rows)}


def gain_by_samples(method: str, params: dict, grid: dict, cases, runtime) -> dict:
    """Per sample count: the best value of the method's gain alone (the rest fixed), tuning cases."""
    name, out = GAIN[method], {}
    for n in SAMPLE_COUNTS:
        line = {v: qs.scene_mean(score(method, {**params, name: v}, cases, (n,), runtime))["rmse"] for v in grid[name]}
        best = min(line, key=line.get)
        out[str(n)] = {name: best, "mean_rmse": line[best], "mean_rmse_at_tuned": line[params[name]]}
    return out


def tune_ssao(cases, runtime) -> dict:
    objective = Objective("ssao", cases["tune"], runtime)
    best, lines = coordinate_search(objective, SSAO_DEFAULT, SSAO_GRID)
    return {"grid": SSAO_GRID, "best": best, "lines": lines, "evaluations": objective.log,
            "gain_by_samples": gain_by_samples("ssao", best, SSAO_GRID, cases["tune"], runtime),
            "default": evaluate("ssao", SSAO_DEFAULT, cases["all"], runtime),
            "tuned": evaluate("ssao", best, cases["all"], runtime)}


def tune_ibao(cases, runtime) -> dict:
    """Search strength and bias from the defaults; the best setting is the recommendation."""
    objective = Objective("ibao", cases["tune"], runtime)
    best, lines = coordinate_search(objective, dict(IBAO_DEFAULT), IBAO_GRID)
    winner = "solid/product"
    variants = {winner: {"best": best, "lines": lines,
                         "sets": sets(score("ibao", best, cases["all"], (TUNE_SAMPLES,), runtime))}}
    log = objective.log
    return {"grid": IBAO_GRID, "variants": variants, "winner": winner, "best": best, "evaluations": log,
            "lines": variants[winner]["lines"],
            "gain_by_samples": gain_by_samples("ibao", best, IBAO_GRID, cases["tune"], runtime),
            "default": evaluate("ibao", IBAO_DEFAULT, cases["all"], runtime),
            "tuned": evaluate("ibao", best, cases["all"], runtime)}


def current_defaults(cases, runtime) -> list[dict]:
    """Rows of every method of the suite at the library's defaults."""
    return qs.run_suite(cases, samples=SAMPLE_COUNTS, device=runtime)


# --------------------------------------------------------------------------- output

SET_NAMES = {"tune": "tuning scenes", "eval": "evaluation scenes"}


def fmt(x: float, figure: str = "") -> str:
    return qs.fmt(x, qs.DIGITS.get(figure, 3))


def change_table(result: dict, radii) -> str:
    """Per set and radius (16 samples): every figure, default → tuned."""
    rows = ["| set | R | " + " | ".join(f"{HEADS[k]} def → tuned" for k in TABLE_FIGURES) + " |",
            "|---|---:|" + "---|" * len(TABLE_FIGURES)]
    for which in ("tune", "eval"):
        for radius in radii:
            d = result["default"]["sets"][which].get(radius, {}).get(TUNE_SAMPLES)
            t = result["tuned"]["sets"][which].get(radius, {}).get(TUNE_SAMPLES)
            if d and t:
                cells = [f"{fmt(d[k], k)} → {fmt(t[k], k)}" for k in TABLE_FIGURES]
                rows.append(f"| {SET_NAMES[which]} | {radius:g} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def samples_table(result: dict, radii) -> str:
    """Mean figures of the tuned setting per sample count, set and radius."""
    rows = ["| samples | set | R | " + " | ".join(HEADS[k] for k in TABLE_FIGURES) + " |",
            "|---:|---|---:|" + "---:|" * len(TABLE_FIGURES)]
    for n in SAMPLE_COUNTS:
        for which in ("tune", "eval"):
            for radius in radii:
                f = result["tuned"]["sets"][which].get(radius, {}).get(n)
                if f:
                    rows.append(f"| {n} | {SET_NAMES[which]} | {radius:g} | "
                                + " | ".join(fmt(f[k], k) for k in TABLE_FIGURES) + " |")
    return "\n".join(rows)


def variants_table(result: dict, radii) -> str:
    """RMSE of each emitter x combine at its own optimum, per set and radius (16 samples)."""
    columns = [(w, r) for w in ("tune", "eval") for r in radii]
    rows = ["| emitter/combine | strength | bias | " + " | ".join(f"RMSE {w} R={r:g}" for w, r in columns)
            + " | grad RMSE eval R=" + f"{radii[0]:g} |", "|---|---:|---:|" + "---:|" * (len(columns) + 1)]
    for name, v in result["variants"].items():
        s = v["sets"]
        cells = [fmt(s[w].get(r, {}).get(TUNE_SAMPLES, {}).get("rmse", float("nan"))) for w, r in columns]
        grad = s["eval"].get(radii[0], {}).get(TUNE_SAMPLES, {}).get("gradient_rmse", float("nan"))
        rows.append(f"| {name} | {v['best']['strength']:g} | {v['best']['bias']:g} | " + " | ".join(cells)
                    + f" | {fmt(grad)} |")
    return "\n".join(rows)


def gain_table(method: str, result: dict) -> str:
    name = GAIN[method]
    rows = [f"| samples | best {name} | mean RMSE there | mean RMSE at the chosen {name} |", "|---|---|---|---|"]
    for n, g in result["gain_by_samples"].items():
        rows.append(f"| {n} | {g[name]:g} | {g['mean_rmse']:.4f} | {g['mean_rmse_at_tuned']:.4f} |")
    return "\n".join(rows)


def lines_table(lines: dict) -> str:
    """Mean RMSE / SSIM of the tuning scenes along each parameter's grid line through the optimum."""
    rows = ["| parameter | mean RMSE / SSIM along its grid (others at the optimum) |", "|---|---|"]
    for name, values in lines.items():
        rows.append(f"| {name} | " + ", ".join(f"{v}: {m['rmse']:.4f} / {m['ssim']:.3f}" for v, m in values.items())
                    + " |")
    return "\n".join(rows)


def defaults_report(rows, radii, suite_scenes) -> str:
    """The scenes and views, then the current defaults: each set per radius at 16 samples, and every view."""
    parts = ["## Scenes and views", "", qs.views_text(suite_scenes), "", "## Current defaults", ""]
    for which, summary in (("eval", qs.evaluation_figures(rows)), ("tune", qs.tuning_figures(rows))):
        for radius in radii:
            parts += [f"### {SET_NAMES[which]}, R = {radius:g}, {TUNE_SAMPLES} samples", ""]
            parts += [qs.summary_table(summary, radius=radius, samples=TUNE_SAMPLES) if summary
                      else "(none in this run: the evaluation scenes need the shared meshes)", ""]
    parts += [f"### every view, R = {radii[0]:g}, {TUNE_SAMPLES} samples (RMSE / gradient RMSE / bias)", "",
              qs.view_table(rows, radius=radii[0], samples=TUNE_SAMPLES), ""]
    return "\n".join(parts)


def report(method: str, result: dict, radii) -> str:
    parts = [f"## {method.upper()}", "", f"chosen on the tuning scenes: `{json.dumps(result['best'])}`", ""]
    if method == "ibao":
        parts += ["### emitter x combine, each at its own optimum (16 samples)", "", variants_table(result, radii), ""]
    parts += [f"### sensitivity at the optimum (tuning scenes, R = {radii[0]:g})", "", lines_table(result["lines"]), "",
              f"### {TUNE_SAMPLES} samples: current default → tuned", "", change_table(result, radii), "",
              "### tuned setting at 8 / 16 / 32 samples", "", samples_table(result, radii), "",
              f"### the gain re-tuned alone per sample count (tuning scenes, R = {radii[0]:g})", "",
              gain_table(method, result), ""]
    return "\n".join(parts)


def save_pngs(directory: Path, results: dict, cases, runtime) -> None:
    """Per case: reference, SSAO and IBAO (default, tuned) and the tuned errors, at 16 samples."""
    from ibao_cl.plotting import pyplot, save_figure

    plt = pyplot()
    directory.mkdir(parents=True, exist_ok=True)
    for case in cases:
        images = {"reference": case.reference}
        for method, run in METHODS.items():
            for which in ("default", "tuned"):
                images[f"{method} {which}"] = qs.runner(run)(
                    case.depth, case.camera, case.normals, radius=case.radius, samples=TUNE_SAMPLES,
                    device=runtime, **results[method][which]["params"])
        errors = {f"{m} tuned - ref": images[f"{m} tuned"] - case.reference for m in METHODS}
        fig, axes = plt.subplots(2, 4, figsize=(16, 5.2))
        for ax, (title, im) in zip(axes.flat, [*images.items(), *errors.items()]):
            signed = title.endswith("- ref")
            ax.imshow(im, cmap="RdBu_r" if signed else "gray", vmin=-0.5 if signed else 0, vmax=0.5 if signed else 1)
            ax.set_title(title, fontsize=9)
        for ax in axes.flat:
            ax.axis("off")
        fig.suptitle(f"{case.scene}/{case.view} ({case.split}), R = {case.radius:g}")
        save_figure(fig, directory / f"{case.scene}-{case.view}-R{case.radius:g}.png")


def parse_args(argv):
    parser = qs.input_arguments(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]))
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "tune.json", help="JSON file of every number")
    parser.add_argument("--radius", type=float, default=1.0, help="tune radius in metres (default 1)")
    parser.add_argument("--check", type=float, nargs="+", default=[0.5],
                        help="check radii as multiples of the tune radius (default 0.5)")
    parser.add_argument("--png", type=Path, default=None, help="folder for comparison images (optional)")
    return parser.parse_args(argv)


def build_inputs(args) -> dict:
    """The suite's cases: all of them, the tuning cases at the tune radius, and the radii (tune first)."""
    radii = (args.radius, *[args.radius * s for s in args.check])
    suite_scenes = qs.scenes(args.scenes, shared=args.shared, log=lambda m: print(m, file=sys.stderr))
    every = qs.build_cases(suite_scenes, size=args.size, radii=radii, rays=args.rays, cache=args.cache,
                           log=lambda m: print(m, file=sys.stderr))
    tune = [c for c in every if c.split == "tune" and c.radius == args.radius]
    return {"all": every, "tune": tune, "radii": radii, "scenes": suite_scenes}


def main(argv=None) -> None:
    args = parse_args(argv)
    start = time.perf_counter()
    runtime = Runtime(args.device)
    cases = build_inputs(args)
    timings = {"inputs_s": time.perf_counter() - start}
    defaults = current_defaults(cases["all"], runtime)
    timings["defaults_s"] = time.perf_counter() - start - timings["inputs_s"]
    print(defaults_report(defaults, cases["radii"], cases["scenes"]), flush=True)
    results = {}
    for method, tune in (("ssao", tune_ssao), ("ibao", tune_ibao)):
        t0 = time.perf_counter()
        results[method] = tune(cases, runtime)
        timings[f"{method}_s"] = time.perf_counter() - t0
        print(report(method, results[method], cases["radii"]), flush=True)
    if args.png:
        save_pngs(args.png, results, cases["all"], runtime)
    timings["total_s"] = time.perf_counter() - start
    config = {"split": qs.SPLIT, "scenes": [s.name for s in cases["scenes"]], "size": list(args.size),
              "rays": args.rays, "radii": cases["radii"], "tune_samples": TUNE_SAMPLES, "device": repr(runtime),
              "views": {s.name: [{"name": v.name, "eye": v.eye, "target": v.target} for v in s.views]
                        for s in cases["scenes"]}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"config": config, "timings": timings, "defaults": defaults, **results},
                                   indent=1, default=float))
    print(f"wrote {args.out}; {timings['total_s']:.0f} s (" + ", ".join(f"{k} {v:.0f}" for k, v in timings.items())
          + ")")


if __name__ == "__main__":
    main()
