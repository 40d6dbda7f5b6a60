"""Device time of IBAO, SSAO and the bilateral filter across commits of this repository.

The version table of docs/PERFORMANCE.md comes from this script::

    python studies/versions.py b592317 91b95f8 db7356c 980bfc0 2ebe42b fa1d60a HEAD --passes 2
    python studies/versions.py HEAD --lanes 1      # the plain GPU-style kernels on PoCL

Each commit is checked out into a temporary git worktree and measured in its
own process (the package of that commit on ``PYTHONPATH``), on the same
input: the built-in nave at 1280x720, default pose, Embree depth and normals
rendered once by the current checkout.  16 samples, radius 1; IBAO is its
whole pass (surfel prepass included where the commit has one).  Every pass
measures all commits in turn; the table reports the median of the passes.
Run it from a checkout (it needs git).

What it measures is fixed across commits, not today's defaults: IBAO as its commit's ``enqueue_ibao``
runs it (surfel prepass, mip chain and de-interleaving filter where the commit has them) at
max_radius_px 32, bias 0.1, strength 1 and the commit's other defaults; SSAO's raw sampling pass; and the
bilateral filter at BilateralParams' own defaults (blur radius and tolerances of the filter alone, not
the filter as ``ssao()`` runs it).  Commits whose registry has pipelines (ibao_cl.methods) add a column
per method at that commit's defaults, every pass of it ("ssao, defaults" is SSAO + bilateral as
``ssao()`` runs it).  ``--rounds`` sets the timed runs per commit and pass (default 7).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# Runs inside the measured commit's package; uses only what every commit has.
MEASURE = r"""
import inspect, json, os, sys, importlib
import numpy as np
import ibao_cl
from ibao_cl.frame import upload_frame
ib, ss, bl = (importlib.import_module(f"ibao_cl.{m}") for m in ("ibao", "ssao", "bilateral"))
DEFAULT_METHODS = ("ibao", "ssao", "hbao", "gtao", "vbao")
depth, normals = np.load(sys.argv[1]), np.load(sys.argv[2])
camera = ibao_cl.Camera.from_fov(depth.shape[1], depth.shape[0], 60.0)
lanes = int(os.environ.get("IBAO_VERSIONS_LANES", "0"))
ROUNDS = int(os.environ.get("IBAO_VERSIONS_ROUNDS", "7"))
frame = upload_frame(depth, camera, normals, lanes=lanes) if lanes else upload_frame(depth, camera, normals)
rt = frame.runtime

def params(cls, **wanted):
    names = inspect.signature(cls.check).parameters
    fallback = {"two_sided": False, "product": False, "emitter": "solid", "combine": "sum", "bias": None,
                "intensity": 1.0, "tile": 4, "seed": 1}
    return cls.check(**{k: v for k, v in {**fallback, **wanted}.items() if k in names})

ip = params(ib.IBAOParams, radius=1.0, samples=16, max_radius_px=32.0, bias=0.1, strength=1.0)
sp = params(ss.SSAOParams, radius=1.0, samples=16)
bp = bl.BilateralParams.check()
out, out2 = (rt.buffer(f"versions:{k}", frame.shape.padded_pixels * 4) for k in ("a", "b"))
cases = {"ibao": lambda: [ib.enqueue_ibao(frame, ip, out)], "ssao": lambda: [ss.enqueue_ssao(frame, sp, out)],
         "bilateral": lambda: [bl.enqueue_bilateral(frame, bp, out, out2)]}
if hasattr(ib, "enqueue_surfels"):
    surfels = (ib.surfel_buffer(frame, ip) if hasattr(ib, "surfel_buffer")  # with the mip chain
               else rt.buffer("versions:surfels", frame.shape.padded_pixels * 8))
    cases["ibao"] = lambda: [ib.enqueue_surfels(frame, ip, surfels), ib.enqueue_ibao(frame, ip, out, surfels=surfels)]
try:  # commits with the registry's pipelines: every method at that commit's defaults, all its passes
    from ibao_cl import methods as registry
    for name in DEFAULT_METHODS:
        buffer = rt.buffer(f"versions:defaults:{name}", frame.shape.padded_pixels * 4)
        cases[f"{name}, defaults"] = registry.method(name).pipeline(frame, {"radius": 1.0, "samples": 16}, buffer)
except (ImportError, AttributeError, KeyError, TypeError):
    pass

def span(events):
    events[-1].wait()
    return (events[-1].profile.end - events[0].profile.start) * 1e-6

for run in cases.values():
    span(run())
times = {k: [] for k in cases}
for _ in range(ROUNDS):
    for k, run in cases.items():
        times[k].append(span(run()))
print(json.dumps({k: float(np.median(v)) for k, v in times.items()}))
"""


def render_inputs(folder: Path) -> tuple[Path, Path]:
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.scenes import builtin

    scene = builtin("nave")
    gb = render_gbuffer(scene.mesh, scene.camera(1280, 720), scene.pose)
    depth, normals = folder / "depth.npy", folder / "normals.npy"
    np.save(depth, gb.depth)
    np.save(normals, gb.normals)
    return depth, normals


def checkout(commit: str, folder: Path) -> Path:
    """A worktree of ``commit`` whose package finds its kernels (mapped by setup.cfg in a real install)."""
    tree = folder / commit
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(tree), commit],
                   check=True, capture_output=True)
    (tree / "src" / "ibao_cl" / "kernels").symlink_to(tree / "kernels")
    return tree


def measure(tree: Path, depth: Path, normals: Path, lanes: int | None, rounds: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "IBAO_VERSIONS_ROUNDS": str(rounds)}
    if lanes:
        env["IBAO_VERSIONS_LANES"] = str(lanes)
    out = subprocess.run([sys.executable, "-c", MEASURE, str(depth), str(normals)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("commits", nargs="+", help="commits to measure (HEAD: the current checkout's commit)")
    parser.add_argument("--passes", type=int, default=2, help="passes over all commits (default 2)")
    parser.add_argument("--rounds", type=int, default=7, help="timed runs per commit and pass (default 7)")
    parser.add_argument("--lanes", type=int, default=None,
                        help="fix the pixels per work-item of every kernel (commits that have lane counts)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="ibao-versions-") as tmp:
        folder = Path(tmp)
        depth, normals = render_inputs(folder)
        trees = {c: checkout(c, folder) for c in args.commits}
        try:
            results = {c: [] for c in args.commits}
            for _ in range(args.passes):
                for commit, tree in trees.items():
                    results[commit].append(measure(tree, depth, normals, args.lanes, args.rounds))
        finally:
            for tree in trees.values():
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                               capture_output=True)
    columns = ["ibao", "ssao", "bilateral"] + sorted({k for runs in results.values() for k in runs[0]} -
                                                     {"ibao", "ssao", "bilateral"})
    print("| commit | " + " | ".join(f"{c} ms" for c in columns) + " |\n|---|" + "---:|" * len(columns))
    for commit, runs in results.items():
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        print(f"| {commit} | " + " | ".join(f"{med[c]:.2f}" if c in med else "–" for c in columns) + " |")


if __name__ == "__main__":
    main()
