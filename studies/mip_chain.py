"""The surfel mip chain's study: IBAO's cap and levels, then its contrast map, on the quality suite.

Research, not part of the package (it is not installed): the tables of docs/TUNING.md, "The surfel mip
chain", from the quality suite's cases (bench/quality_suite.py: 320x180, 1024-ray references, R = 0.5 and
1; tuning scenes and held-out ones), 16 samples unless said.  Figures are means over views, then scenes.

Command line (from the repository root; references cached as the suite caches them)::

    python studies/mip_chain.py --shared DIR [--cache DIR] [--part caps|contrast|samples]
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from ibao_cl.bench import quality_suite as qs

#: The contrast map of the caps table: the defaults before the chain.
BEFORE = {"bias": 0.15, "strength": 0.7, "power": 1.5}
CAPS = [("IBAO before: cap 128, no chain", {"max_radius_px": 128.0, "mip_levels": 0}),
        *[(f"chain, cap {cap:g}, {levels} levels", {"max_radius_px": cap, "mip_levels": levels})
          for cap, levels in ((32, 4), (16, 5), (12, 5), (8, 3), (8, 4), (8, 5), (8, 7), (6, 5), (6, 7), (4, 5),
                              (4, 7), (3, 5), (3, 7), (2, 5))],
        *[(f"fixed pattern, no filter, chain cap {cap:g}, {levels} levels",
           {"pattern": "fixed", "max_radius_px": cap, "mip_levels": levels}) for cap, levels in ((32, 4), (16, 5))]]
CONTRAST_GRID = {"bias": (0.1, 0.15, 0.2), "strength": (0.6, 0.7, 0.8, 0.9), "power": (1.25, 1.5, 1.75, 2.0)}
SAMPLE_CANDIDATES = ({"bias": 0.15, "strength": 0.7, "power": 1.5}, {"bias": 0.1, "strength": 0.6, "power": 1.75},
                     {"bias": 0.1, "strength": 0.7, "power": 1.5}, {"bias": 0.15, "strength": 0.6, "power": 1.75})


def means(rows, split: str, samples: int = 16) -> dict:
    """r, RMSE and bias of ``rows`` of one split: the mean over views within each scene, then over scenes."""
    by_scene: dict = {}
    for r in rows:
        if r["split"] == split and r["samples"] == samples:
            by_scene.setdefault(r["scene"], []).append(r)
    return {k: float(np.mean([np.mean([x[k] for x in v]) for v in by_scene.values()])) for k in ("r", "rmse", "bias")}


def line(label: str, rows, samples: int = 16) -> str:
    t, e = means(rows, "tune", samples), means(rows, "eval", samples)
    return f"| {label} | {t['r']:.3f} | {t['rmse']:.4f} | {e['r']:.3f} | {e['rmse']:.4f} |"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", default=None, help="folder whose scenes/ holds the real meshes")
    parser.add_argument("--cache", default=None, help="reference cache (default: the suite's)")
    parser.add_argument("--part", default="caps", choices=("caps", "contrast", "samples"))
    args = parser.parse_args(argv)
    cases = qs.build_cases(qs.scenes(shared=args.shared), cache=args.cache, log=print)
    print("| variant | tune r | tune RMSE | held-out r | held-out RMSE |\n|---|---:|---:|---:|---:|")
    if args.part == "caps":
        print(line("SSAO + bilateral (for scale)", qs.score("ssao", cases, samples=(16,))))
        for label, params in CAPS:
            print(line(label, qs.score("ibao", cases, samples=(16,), params={**BEFORE, **params})), flush=True)
    elif args.part == "contrast":
        for values in itertools.product(*CONTRAST_GRID.values()):
            params = dict(zip(CONTRAST_GRID, values))
            print(line(", ".join(f"{k} {v:g}" for k, v in params.items()),
                       qs.score("ibao", cases, samples=(16,), params=params)), flush=True)
    else:
        for params in SAMPLE_CANDIDATES:
            rows = qs.score("ibao", cases, samples=(8, 16, 32), params=params)
            for n in (8, 16, 32):
                print(line(f"{', '.join(f'{k} {v:g}' for k, v in params.items())}; {n} samples", rows, n), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
