"""Final power for SSAO and HBAO: tune ``power`` with the gain it trades against, on the tuning scenes.

Run from the repository root (the real scenes need ``--shared DIR`` or ``$IBAO_CL_SHARED``: a
folder whose ``scenes/`` holds the meshes, see bench/quality_suite.py)::

    export POCL_CACHE_DIR=/tmp/pocl-power
    python studies/power_study.py [--shared DIR] [--cache DIR] [--out power.json]

What it does (docs/TUNING.md, "Final power for SSAO and HBAO"):

1. A full grid of ``power`` (eighths, 0.75 to 4) x the gain (SSAO ``intensity``, HBAO
   ``strength``) on the quality suite's *tuning* scenes (the procedural scenes and Sponza),
   R = 1 m, 16 samples, the default seed: mean RMSE and r (views averaged within a scene, each
   scene once).  Two placements of the exponent are scored: in the sampling kernel, before the
   bilateral filter (``ssao(..., power=p)``, what the library does), and after it
   (``A_filtered ** p`` in NumPy, for the measurement only).
2. The ridge: each power at the gain of least RMSE, re-scored (that gain and its two grid
   neighbours) over :data:`SEEDS` of the noise tile, because the seed alone moves the RMSE more than
   the ridge varies.  The candidate is the smallest power whose seed-mean RMSE lies within
   :data:`TIE` of the ridge's least and whose R = 0.5 figures (seed means) are no worse in RMSE or r
   than the defaults before the exponent (``power = 1``): along a flat ridge the smaller power keeps
   the gain nearer 1 and full occlusion nearer 0.
3. The candidate is adopted only if it improves the tuning scenes' RMSE *and* r at R = 1 over those
   defaults, with the default seed and over the seeds.
4. The held-out *evaluation* scenes (the bunny and dragon rooms), which no step above reads, at the
   defaults before and at the candidate, 8 / 16 / 32 samples, R = 1 and 0.5.

Deterministic; nothing here changes the library's defaults.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ibao_cl import Runtime
from ibao_cl.bench import quality_suite as qs
from ibao_cl.hbao import hbao
from ibao_cl.ssao import DEFAULT_SEED, ssao  # HBAO's default seed is the same

POWERS = tuple(k / 8 for k in range(6, 33))  #: 0.75 to 4 in eighths
GAINS = {
    "ssao": ("intensity", tuple(k / 8 for k in range(4, 21))),  # 0.5 to 2.5
    "hbao": ("strength", tuple(k / 20 for k in range(8, 25))),  # 0.4 to 1.2
}
#: The defaults before the exponent existed (power = 1): the baseline of every comparison.
BEFORE = {"ssao": {"intensity": 2.0, "power": 1.0}, "hbao": {"strength": 1.0, "power": 1.0}}
TUNE_RADIUS, CHECK_RADIUS, TUNE_SAMPLES = 1.0, 0.5, 16
#: Seeds of the second stage: the default and five others.  The tile's seed alone moves SSAO's
#: tuning RMSE by about 0.0045 (standard deviation) and HBAO's by 0.0005, more than the ridge varies.
SEEDS = (DEFAULT_SEED, 1, 2, 3, 4, 5)
#: Ridge RMSEs (seed means) within this of the least are a tie, which goes to the smaller power.
TIE = 0.0005
FIGURES = qs.FIGURES


def _after(function):
    """``function`` (blurred, power 1) with ``A ** power`` applied to the filtered image."""
    def run(depth, camera, normals, *, radius, samples, device=None, power=1.0, **params):
        ao = function(depth, camera, normals=normals, radius=radius, samples=samples, device=device, power=1.0,
                      **params)
        return np.power(ao.astype(np.float64), power).astype(np.float32)
    return run


def _before(function):
    def run(depth, camera, normals, *, radius, samples, device=None, **params):
        return function(depth, camera, normals=normals, radius=radius, samples=samples, device=device, **params)
    return run


VARIANTS = {  #: name: (method, placement, runner)
    "ssao": ("ssao", "before the filter", _before(ssao)),
    "ssao-after": ("ssao", "after the filter", _after(ssao)),
    "hbao": ("hbao", "before the filter", _before(hbao)),
    "hbao-after": ("hbao", "after the filter", _after(hbao)),
}


class Scorer:
    """Figures of one variant and setting over a set of cases, memoised."""

    def __init__(self, cases, runtime):
        self.cases, self.runtime, self.memo = cases, runtime, {}

    def __call__(self, variant: str, params: dict, *, radius: float, samples: int, split: str = "tune") -> dict:
        key = (variant, tuple(sorted(params.items())), radius, samples, split)
        if key not in self.memo:
            cases = [c for c in self.cases if c.radius == radius and c.split == split]
            rows = qs.score(VARIANTS[variant][2], cases, samples=(samples,), device=self.runtime, params=params,
                            name=variant)
            self.memo[key] = qs.summarise(rows)[variant][radius][samples]
        return self.memo[key]


def grid(scorer: Scorer, variant: str) -> dict:
    """``{(power, gain): figures}`` at the tune radius and sample count."""
    gain_name, gains = GAINS[VARIANTS[variant][0]]
    return {(p, g): scorer(variant, {"power": p, gain_name: g}, radius=TUNE_RADIUS, samples=TUNE_SAMPLES)
            for p in POWERS for g in gains}


def f(x, digits=4):
    return qs.fmt(x, digits)


def grid_table(figures: dict, variant: str, key: str) -> str:
    gain_name, gains = GAINS[VARIANTS[variant][0]]
    lines = [f"| power \\ {gain_name} | " + " | ".join(f"{g:g}" for g in gains) + " |",
             "|---:|" + "---:|" * len(gains)]
    for p in POWERS:
        lines.append(f"| {p:g} | " + " | ".join(f(figures[(p, g)][key]) for g in gains) + " |")
    return "\n".join(lines)


def figures_row(label: str, fig: dict) -> str:
    return f"| {label} | " + " | ".join(f(fig[k], qs.DIGITS.get(k, 3)) for k in FIGURES) + " |"


FIG_HEAD = ("| setting | r | RMSE | SSIM | gradient RMSE | noise | bias |\n"
            "|---|---:|---:|---:|---:|---:|---:|")


def _mean(figures: list[dict]) -> dict:
    return {k: float(np.mean([fig[k] for fig in figures])) for k in FIGURES}


def study(cases, runtime, log=print) -> dict:
    scorer = Scorer(cases, runtime)

    def seeds(variant, params, *, radius=TUNE_RADIUS, samples=TUNE_SAMPLES, split="tune"):
        """Figures averaged over :data:`SEEDS` of the noise tile (and SSAO's kernel)."""
        return _mean([scorer(variant, {**params, "seed": seed}, radius=radius, samples=samples, split=split)
                      for seed in SEEDS])

    result = {}
    # Step 1: the grid, every placement.
    for variant in VARIANTS:
        method, placement, _ = VARIANTS[variant]
        gain_name, gains = GAINS[method]
        figures = grid(scorer, variant)
        best = min(figures, key=lambda k: (figures[k]["rmse"], k))
        ridge = {p: min(gains, key=lambda g: (figures[(p, g)]["rmse"], g)) for p in POWERS}
        result[variant] = {"grid": {f"{p:g},{g:g}": v for (p, g), v in figures.items()},
                           "best": {"power": best[0], gain_name: best[1]}, "ridge": ridge}
        log(f"## {variant}: power {placement}, tuning scenes, R = {TUNE_RADIUS:g}, {TUNE_SAMPLES} samples, "
            f"seed {DEFAULT_SEED}\n")
        log(f"### mean RMSE\n\n{grid_table(figures, variant, 'rmse')}\n")
        log(f"### mean r\n\n{grid_table(figures, variant, 'r')}\n")
        log(f"least RMSE: power {best[0]:g}, {gain_name} {best[1]:g}: RMSE {f(figures[best]['rmse'])}, "
            f"r {f(figures[best]['r'])}\n")
    # Steps 2 and 3: the ridge over seeds, the check, the choice, the evaluation scenes.
    for method in ("ssao", "hbao"):
        gain_name, gains = GAINS[method]
        before = BEFORE[method]
        ridge = result[method]["ridge"]
        seed_ridge = {}
        for p in POWERS:  # each power's gain, and its neighbours on the grid, averaged over the seeds
            at = gains.index(ridge[p])
            near = gains[max(at - 1, 0): at + 2]
            means = {g: seeds(method, {"power": p, gain_name: g}) for g in near}
            g = min(near, key=lambda g: (means[g]["rmse"], g))
            seed_ridge[p] = (g, means[g])
        least = min(v[1]["rmse"] for v in seed_ridge.values())
        old_half = seeds(method, before, radius=CHECK_RADIUS)
        candidate = None
        for p in POWERS:  # the smallest power within the tie of the least, that passes the check
            g, fig = seed_ridge[p]
            half = seeds(method, {"power": p, gain_name: g}, radius=CHECK_RADIUS)
            if fig["rmse"] <= least + TIE and half["rmse"] <= old_half["rmse"] and half["r"] >= old_half["r"]:
                candidate = {"power": p, gain_name: g}
                break
        chosen = candidate or before
        log(f"## {method}: the ridge, tuning scenes, 16 samples: each power at its best {gain_name} "
            f"(mean over seeds {', '.join(map(str, SEEDS))})\n")
        log(f"| power | {gain_name} | RMSE R=1 | r R=1 | RMSE R=0.5 | r R=0.5 | RMSE R=1, seed {DEFAULT_SEED} | "
            f"RMSE 8 | RMSE 32 | after the filter: RMSE R=1 ({gain_name}), seed {DEFAULT_SEED} |\n"
            "|---:|---:|" + "---:|" * 8)
        ridge_after = result[f"{method}-after"]["ridge"]
        old = seeds(method, before)
        log(f"| before: 1 | {before[gain_name]:g} | {f(old['rmse'])} | {f(old['r'])} | {f(old_half['rmse'])} | "
            f"{f(old_half['r'])} | {f(scorer(method, before, radius=TUNE_RADIUS, samples=16)['rmse'])} | "
            f"{f(seeds(method, before, samples=8)['rmse'])} | {f(seeds(method, before, samples=32)['rmse'])} | |")
        for p in POWERS:
            g, one = seed_ridge[p]
            s = {"power": p, gain_name: g}
            half = seeds(method, s, radius=CHECK_RADIUS)
            shipped = scorer(method, s, radius=TUNE_RADIUS, samples=16)
            after = scorer(f"{method}-after", {"power": p, gain_name: ridge_after[p]}, radius=TUNE_RADIUS,
                           samples=16)
            mark = "**" if s == chosen else ""
            log(f"| {mark}{p:g}{mark} | {g:g} | {f(one['rmse'])} | {f(one['r'])} | {f(half['rmse'])} | "
                f"{f(half['r'])} | {f(shipped['rmse'])} | {f(seeds(method, s, samples=8)['rmse'])} | "
                f"{f(seeds(method, s, samples=32)['rmse'])} | {f(after['rmse'])} ({ridge_after[p]:g}) |")
        log(f"\nleast RMSE on the ridge {f(least)}; candidate (the smallest power within {TIE:g} of it that "
            f"passes the check at R = {CHECK_RADIUS:g}): "
            + (", ".join(f"{k} {v:g}" for k, v in chosen.items()) if candidate else "none") + "\n")
        new = {r: scorer(method, chosen, radius=r, samples=16) for r in (TUNE_RADIUS, CHECK_RADIUS)}
        olds = {r: scorer(method, before, radius=r, samples=16) for r in (TUNE_RADIUS, CHECK_RADIUS)}
        new_mean = seeds(method, chosen)
        adopt = bool(candidate) and all(
            n["rmse"] < o["rmse"] and n["r"] > o["r"] for n, o in ((new[TUNE_RADIUS], olds[TUNE_RADIUS]),
                                                                  (new_mean, old)))
        result[method].update(seed_ridge={p: {"gain": g, **fig} for p, (g, fig) in seed_ridge.items()},
                              chosen=chosen, adopt=adopt)
        label_old = ", ".join(f"{k} {v:g}" for k, v in before.items())
        label_new = ", ".join(f"{k} {v:g}" for k, v in chosen.items())
        log(f"## {method}: before ({label_old}) and the candidate ({label_new}), tuning scenes, 16 samples, "
            f"seed {DEFAULT_SEED}\n")
        log(FIG_HEAD)
        for r in (TUNE_RADIUS, CHECK_RADIUS):
            log(figures_row(f"R = {r:g}, before", olds[r]))
            log(figures_row(f"R = {r:g}, candidate", new[r]))
        log(f"\nRMSE {olds[TUNE_RADIUS]['rmse']:.4f} → {new[TUNE_RADIUS]['rmse']:.4f}, r {olds[TUNE_RADIUS]['r']:.4f} "
            f"→ {new[TUNE_RADIUS]['r']:.4f} at R = 1 (over the seeds: {old['rmse']:.4f} → {new_mean['rmse']:.4f}, "
            f"{old['r']:.4f} → {new_mean['r']:.4f}); adopt (RMSE and r both better): {'yes' if adopt else 'no'}\n")
        log(f"## {method}: evaluation scenes (held out), before and the candidate, seed {DEFAULT_SEED}\n")
        log("| setting | samples | R | r | RMSE | SSIM | gradient RMSE | noise | bias |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        evaluation = {}
        for label, s in (("before", before), ("candidate", chosen)):
            for r in (TUNE_RADIUS, CHECK_RADIUS):
                for n in (8, 16, 32):
                    fig = scorer(method, s, radius=r, samples=n, split="eval")
                    evaluation[f"{label},{r:g},{n}"] = fig
                    cells = " | ".join(f(fig[k], qs.DIGITS.get(k, 3)) for k in FIGURES)
                    log(f"| {label} | {n} | {r:g} | {cells} |")
        result[method]["evaluation"] = evaluation
        log("")
    return result


def main(argv=None) -> None:
    parser = qs.input_arguments(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]))
    parser.add_argument("--out", type=Path, default=None, help="JSON of every figure")
    args = parser.parse_args(argv)
    suite_scenes = qs.scenes(args.scenes, shared=args.shared, log=lambda m: print(m, file=sys.stderr))
    cases = qs.build_cases(suite_scenes, size=args.size, radii=(TUNE_RADIUS, CHECK_RADIUS), rays=args.rays,
                           cache=args.cache, log=lambda m: print(m, file=sys.stderr))
    result = study(cases, Runtime(args.device))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1, default=str))


if __name__ == "__main__":
    main()
