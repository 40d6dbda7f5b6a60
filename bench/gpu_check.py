"""One short, prepared run for a borrowed GPU: the bench at 1280x720 and 1920x1080, IBAO's passes, the
cache model's prediction for that GPU, and Nsight Compute's hit rates where it can profile the kernels.

    python bench/gpu_check.py --out DIR [--device NVIDIA] [--preset h100] [--repeats 10] [--budget 540]

Each step runs as its own process with a time limit, writes into DIR, and is reported and skipped if
it fails, so that a session with minutes of GPU time gets every figure the time allows:

1. ``devices``: the OpenCL devices (``python -m ibao_cl devices``).
2. ``bench-WxH``: ``python -m ibao_cl bench --samples 16 --size WxH --device D`` at both sizes (every
   registered method, device time from OpenCL events, quality at 320x180).
3. ``passes-WxH``: ``bench/paper_variant.py`` at both sizes: IBAO's passes, its paper
   variant, SSAO + bilateral and raw SSAO in interleaved rounds.
4. ``profile-P``: the cache model's replay of ssao-raw and ibao at 1920x1080 for the preset of the
   GPU (``--preset``; by default chosen from the device's name), the prediction to set beside 5.
5. ``ncu``: if ``ncu`` is on PATH, Nsight Compute's L1/TEX and L2 sector hit rates of the same
   kernels at 1920x1080.  Nsight Compute profiles CUDA kernels; if it records none of these OpenCL
   kernels, the summary says so.

``DIR/summary.md`` holds the 16-sample table of every method and size, the issue's GPU targets
(IBAO at least 3x SSAO + bilateral; IBAO(16) at 1920x1080 within 0.25 ms on an H100-class card)
against what was measured, and predicted against measured hit rates; ``DIR/summary.json`` the same.
Runs on any device (``--device pocl`` checks the script itself on a CPU).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

SIZES = ("1280x720", "1920x1080")
PROFILE_SIZE = "1920x1080"
PROFILED = ("ssao-raw", "ibao")
#: The issue's GPU targets: IBAO / (SSAO + bilateral) speed, and IBAO(16) at 1920x1080 on an H100-class card.
TARGET_SPEEDUP = 3.0
TARGET_1080P_MS = 0.25
#: Presets of the cache model by a device-name fragment (first match); h100 stands in for H200 (same GH100 SM).
PRESET_BY_NAME = (("H100", "h100"), ("H200", "h100"), ("GH200", "h100"), ("RTX 30", "ga102"), ("A10", "ga102"),
                  ("RX 68", "rdna2"), ("RX 69", "rdna2"))
NCU_METRICS = ("l1tex__t_sector_hit_rate.pct", "lts__t_sector_hit_rate.pct")
#: Runs each profiled kernel once at PROFILE_SIZE on the nave (for ncu to record).
NCU_PROGRAM = """
import sys, ibao_cl
from ibao_cl.scenes import builtin
w, h = (int(v) for v in sys.argv[1].split("x"))
scene = builtin("nave"); camera = scene.camera(w, h)
gb = ibao_cl.render_gbuffer(scene.mesh, camera, scene.pose)
ibao_cl.ssao(gb.depth, camera, normals=gb.normals, blur=False, device=sys.argv[2])
ibao_cl.ibao(gb.depth, camera, normals=gb.normals, device=sys.argv[2])
"""


class Steps:
    """Runs the steps as subprocesses within one overall time budget, recording each outcome."""

    def __init__(self, out: Path, budget_s: float):
        self.out, self.deadline, self.log = out, time.monotonic() + budget_s, []

    def run(self, name: str, argv: list[str], *, limit_s: float) -> str | None:
        """stdout of ``argv`` (also in DIR/name.log), or None if it failed or the budget is spent."""
        left = self.deadline - time.monotonic()
        if left < 5:
            self.log.append({"step": name, "status": "skipped: no time left"})
            return None
        limit = min(limit_s, left)
        start = time.monotonic()
        try:
            done = subprocess.run(argv, capture_output=True, text=True, timeout=limit)
        except subprocess.TimeoutExpired as exc:
            self._keep(name, exc.stdout, exc.stderr)
            self.log.append({"step": name, "status": f"timed out after {limit:.0f} s"})
            return None
        self._keep(name, done.stdout, done.stderr)
        seconds = round(time.monotonic() - start, 1)
        if done.returncode != 0:
            last = (done.stderr or done.stdout).strip().splitlines()[-1:] or [""]
            self.log.append({"step": name, "status": f"failed (exit {done.returncode}): {last[0]}", "s": seconds})
            return None
        self.log.append({"step": name, "status": "ok", "s": seconds})
        return done.stdout

    def _keep(self, name: str, stdout, stderr) -> None:
        text = (stdout or "") if isinstance(stdout, str) else (stdout or b"").decode(errors="replace")
        text += (stderr or "") if isinstance(stderr, str) else (stderr or b"").decode(errors="replace")
        (self.out / f"{name}.log").write_text(text, encoding="utf-8")


def preset_for(device_label: str) -> str:
    for fragment, preset in PRESET_BY_NAME:
        if fragment.lower() in device_label.lower():
            return preset
    return "h100"


def bench_table(bench_json: Path) -> dict[str, float]:
    """Method -> 16-sample device ms from a bench.json."""
    results = json.loads(bench_json.read_text())["results"]
    return {r["method"]: r["device_ms_median"] for r in results if r["samples"] == 16}


def predicted_hit_rates(profile_json: Path) -> dict[str, dict]:
    reports = json.loads(profile_json.read_text())["reports"]
    return {name: {"l1": r["overall"]["l1"]["sector_hit_rate"], "l2": r["overall"]["l2"]["sector_hit_rate"]}
            for name, r in reports.items()}


def ncu_hit_rates(text: str) -> dict[str, dict]:
    """Kernel name -> {metric: value (0-1)} from ``ncu --csv`` output (the last launch of each name)."""
    start = text.find('"ID"')
    rows = csv.DictReader(io.StringIO(text[start:])) if start >= 0 else []
    found: dict[str, dict] = {}
    for row in rows:
        name, metric = row.get("Kernel Name", ""), row.get("Metric Name", "")
        if metric in NCU_METRICS:
            value = float(row["Metric Value"].replace(",", "")) / 100.0
            found.setdefault(name, {})["l1" if metric.startswith("l1tex") else "l2"] = value
    return found


def summary(out: Path, device: str, preset: str, steps: Steps) -> dict:
    result = {"device": device, "preset": preset, "steps": steps.log, "bench_ms_16": {}, "targets": {}}
    for size in SIZES:
        path = out / f"bench-{size}" / "bench.json"
        if path.exists():
            result["bench_ms_16"][size] = bench_table(path)
    for size, table in result["bench_ms_16"].items():
        if "ibao" in table and "ssao" in table:
            result["targets"][f"ibao vs ssao, {size} (target >= {TARGET_SPEEDUP}x)"] = table["ssao"] / table["ibao"]
    big = result["bench_ms_16"].get("1920x1080", {})
    if "ibao" in big:
        result["targets"][f"ibao(16) ms at 1920x1080 (target <= {TARGET_1080P_MS} on an H100-class card)"] = big["ibao"]
    profile = out / f"profile-{preset}" / "profile.json"
    result["predicted"] = predicted_hit_rates(profile) if profile.exists() else {}
    ncu_log = out / "ncu.log"
    result["ncu"] = ncu_hit_rates(ncu_log.read_text()) if ncu_log.exists() else None
    return result


def write_markdown(out: Path, result: dict) -> None:
    lines = [f"# GPU check: {result['device']} (cache-model preset {result['preset']})", ""]
    for size, table in result["bench_ms_16"].items():
        lines += [f"## {size}, 16 samples, device ms", "", "| method | ms |", "|---|---:|"]
        lines += [f"| {m} | {ms:.3f} |" for m, ms in table.items()] + [""]
    lines += ["## Targets", ""] + [f"- {k}: {v:.3f}" for k, v in result["targets"].items()] + [""]
    lines += ["## L1 / L2 sector hit rates: cache model against Nsight Compute", "",
              "| kernel | predicted L1 | predicted L2 | ncu L1 | ncu L2 |", "|---|---:|---:|---:|---:|"]
    ncu = result["ncu"] or {}
    for kernel, p in result["predicted"].items():
        measured = next((v for k, v in ncu.items() if k.split("(")[0].strip() == kernel.replace("-raw", "")), {})
        lines.append(f"| {kernel} | {p['l1']:.3f} | {p['l2']:.3f} | {measured.get('l1', float('nan')):.3f} | "
                     f"{measured.get('l2', float('nan')):.3f} |")
    if result["ncu"] is None:
        lines += ["", "ncu is not on PATH here."]
    elif not result["ncu"]:
        lines += ["", "ncu ran but recorded none of these kernels (Nsight Compute profiles CUDA kernels, not "
                      "OpenCL ones): see ncu.log."]
    lines += ["", "## Steps", ""] + [f"- {s['step']}: {s['status']}" + (f" ({s['s']} s)" if "s" in s else "")
                                     for s in result["steps"]]
    (out / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for every step's output (made if missing)")
    parser.add_argument("--device", default="NVIDIA", help="OpenCL device by name substring (default NVIDIA)")
    parser.add_argument("--preset", default=None, help="cache-model preset (default: from the device's name)")
    parser.add_argument("--repeats", type=int, default=10, help="bench rounds (default 10)")
    parser.add_argument("--budget", type=float, default=540.0, help="seconds for all steps (default 540)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = Steps(out, args.budget)
    py = sys.executable
    listing = steps.run("devices", [py, "-m", "ibao_cl", "devices"], limit_s=60) or ""
    device = next((line.strip() for line in listing.splitlines() if args.device.lower() in line.lower()), args.device)
    preset = args.preset or preset_for(device)
    for size in SIZES:
        steps.run(f"bench-{size}", [py, "-m", "ibao_cl", "bench", "--samples", "16", "--size", size, "--device",
                                    args.device, "--repeats", str(args.repeats), "--out", str(out / f"bench-{size}")],
                  limit_s=240)
        steps.run(f"passes-{size}", [py, "-m", "ibao_cl.bench.paper_variant", "--size", size, "--device", args.device],
                  limit_s=90)
    steps.run(f"profile-{preset}", [py, "-m", "ibao_cl", "profile", "--scene", "nave", "--size", PROFILE_SIZE,
                                    "--preset", preset, "--methods", ",".join(PROFILED), "--path-frames", "0",
                                    "--out", str(out / f"profile-{preset}")], limit_s=180)
    if shutil.which("ncu"):
        steps.run("ncu", ["ncu", "--csv", "--metrics", ",".join(NCU_METRICS), py, "-c", NCU_PROGRAM, PROFILE_SIZE,
                          args.device], limit_s=180)
    result = summary(out, device, preset, steps)
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    write_markdown(out, result)
    print((out / "summary.md").read_text(encoding="utf-8"))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
