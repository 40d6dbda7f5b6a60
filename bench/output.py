"""The bench's outputs: the table on stdout, bench.json and bench.png."""

from __future__ import annotations

import json
import os

import numpy as np

from ibao_cl.io import atomic_write
from ibao_cl.plotting import pyplot, save_figure, style
from ibao_cl.quality import plot_pareto


def _fmt(value, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and not np.isfinite(value)) else format(value, spec)


def legend(report: dict) -> list[str]:
    """What every column and line of :func:`table` means."""
    p = report["parameters"]
    return [
        "",
        "columns:",
        "  N            samples per pixel",
        "  device ms    the method's kernels per frame, first start to last end (OpenCL events): median over the "
        "rounds, (min-max) beside it",
        "  wall ms      the public library call (upload, kernels, download), median",
        "  Gsamples/s   pixels x N per second of device time, in billions",
        "  vs ssao      the baseline's device time (ssao: SSAO + bilateral) divided by this method's at the same N"
        " (above 1: faster)",
        "  %gather      Gsamples/s as a share of the device's ceiling for nearby gathers (the ceilings line)",
        "  %div/sqrt    divisions and square roots per second (pairs per sample x Gsamples/s) as a share of the "
        "div+sqrt ceiling",
        f"  RMSE         root-mean-square error against the ray-traced reference at {p['quality_size'][0]}x"
        f"{p['quality_size'][1]}, {p['quality_rays']} rays per pixel (0 is exact)",
        "  SSIM         structural similarity to the same reference (1 is identical)",
        "  gradRMSE     RMSE of the image's x and y differences against the reference's (penalises spurious "
        "edges, banding and noise)",
        "  front        * where no other point is both faster (device ms) and closer to the reference (RMSE): the "
        "Pareto front of the quality-against-time chart",
        "  path         device time per frame along the fly-through; swing = slowest frame over fastest (max/min) "
        "and over the median",
        "  trace switch IBAO's kernel as built (IBAO_TRACE off) against its source with the trace lines deleted; "
        "a ratio near 1 means the profiler's switch costs nothing when off",
    ] + ([
        "  simulated    the profiler's L1 misses and DRAM bytes per frame along the path on a GPU cache model, "
        "and their swings (--profile)",
        "  traffic      the profiler's DRAM bytes per pixel of every pass of the method (each traced and replayed "
        "cold on the model, summed) on the timed view and size (--profile): bench.png's quality-against-traffic "
        "chart",
    ] if report.get("simulated_path") else [])


def table(report: dict) -> str:
    """Per method and sample count: device ms (median, min-max), G samples/s, ratio, quality; a legend under it."""
    m, c = report["machine"], report["ceilings"]
    size = f"{report['results'][0]['width']}x{report['results'][0]['height']}" if report["results"] else "-"
    lines = [
        f"{m['device']} ({m['platform']}, {m['device_type']}, {m['compute_units']} CUs, driver {m['driver_version']})",
        f"host: {m['host_cpu']}; ibao_cl {m['package_version']} {m['git_commit'] or ''}"
        f"{' (with uncommitted changes)' if m.get('git_dirty') else ''}".rstrip(),
        f"ceilings: {c['fma_gflops']:.1f} GFLOP/s multiply-add, {c['div_sqrt_gops']:.2f} G div+sqrt/s, "
        f"{c['stream_gbps']:.1f} GB/s stream, gathers {c['gather_nearby_gsps']:.2f} G/s nearby, "
        f"{c['gather_scattered_gsps']:.2f} G/s scattered",
        f"{report['scene']} {size}, radius {report['radius']:.4g}; device time = OpenCL events, median of "
        f"{report['parameters']['repeats']} interleaved rounds; quality at "
        f"{report['parameters']['quality_size'][0]}x{report['parameters']['quality_size'][1]}, "
        f"{report['parameters']['quality_rays']} rays",
        "",
        "method           N  device ms     (min-max)      wall ms  Gsamples/s      vs ssao  %gather  %div/sqrt"
        "   RMSE   SSIM  gradRMSE  front",
    ]
    for r in report["results"]:
        spread = f"({r['device_ms_min']:.2f}-{r['device_ms_max']:.2f})"
        lines.append(
            f"{r['method']:16s} {r['samples']:2d} {r['device_ms_median']:9.2f} {spread:17s} "
            f"{r['wall_ms_median']:8.1f} {r['gsamples_per_s']:10.3f} "
            f"{_fmt(r['speedup_vs_baseline'], '11.2f')}x {100 * r['fraction_of_nearby_gathers']:7.0f}% "
            f"{100 * r['fraction_of_div_sqrt']:8.0f}%  {_fmt(r.get('rmse'), '.4f')}  {_fmt(r.get('ssim'), '.3f')}  "
            f"{_fmt(r.get('gradient_rmse'), '8.4f')}  {'*' if r.get('pareto') else ''}"
        )
    lines.append("")
    for name, path in report["path"].items():
        s = path["swing"]
        times = [f["device_ms_median"] for f in path["frames"]]
        lines.append(f"path, {name} ({path['samples']} samples, {len(times)} frames): {min(times):.2f}-"
                     f"{max(times):.2f} ms, swing max/min {_fmt(s['max_over_min'], '.2f')}, "
                     f"max/median {_fmt(s['max_over_median'], '.2f')}")
    if report.get("trace_switch"):
        t = report["trace_switch"]
        lines.append(f"trace switch off: {t['kernel']} as built {t['ms']['as built']:.2f} ms, with its trace lines "
                     f"deleted {t['ms']['trace lines deleted']:.2f} ms (ratio {t['ratio']:.3f})")
    if report.get("traffic"):
        t = report["traffic"]
        lines.append(f"modelled traffic ({t['preset']}, {t['size'][0]}x{t['size'][1]}, every pass replayed cold), "
                     f"DRAM bytes per pixel; * the front of RMSE against it:")
        for r in report["results"]:
            lines.append(f"  {r['method']:16s} {r['samples']:2d} {r['dram_bytes_per_pixel']:8.1f}  "
                         f"{_fmt(r.get('rmse'), '.4f')}  {'*' if r.get('traffic_pareto') else ''}")
    if report.get("simulated_path"):
        for name, sim in report["simulated_path"].items():
            lines.append(f"simulated ({sim['preset']}, {sim['size'][0]}x{sim['size'][1]}), {name}: L1 misses swing "
                         f"max/min {_fmt(sim['swing']['l1_misses']['max_over_min'], '.2f')}, DRAM bytes swing "
                         f"max/min {_fmt(sim['swing']['dram_bytes']['max_over_min'], '.2f')}")
    return "\n".join(lines + legend(report))


def write_json(report: dict, path: str | os.PathLike) -> None:
    with atomic_write(path) as temporary, open(temporary, "w", encoding="utf-8") as handle:
        json.dump(report, handle, indent=1)
        handle.write("\n")


def write_png(report: dict, path: str | os.PathLike) -> None:
    """bench.png: :func:`figure`, saved."""
    save_figure(figure(report), path)


def figure(report: dict):
    """Fig. 5 (device ms against samples, one line per method), quality against time, frame time along the
    path; with ``--profile`` also quality against modelled memory traffic.  Each method in its registry
    style (:func:`ibao_cl.plotting.style`) in every panel."""
    plt = pyplot()
    traffic = report.get("traffic")
    fig, axes = plt.subplots(1, 4 if traffic else 3, figsize=(25 if traffic else 19, 4.8))
    left, middle, right = axes[:3]
    methods = list(dict.fromkeys(r["method"] for r in report["results"]))
    for name in methods:
        rows = [r for r in report["results"] if r["method"] == name]
        n = [r["samples"] for r in rows]
        med = np.array([r["device_ms_median"] for r in rows])
        lo = med - np.array([r["device_ms_min"] for r in rows])
        hi = np.array([r["device_ms_max"] for r in rows]) - med
        left.errorbar(n, med, yerr=[lo, hi], capsize=3, label=name, **{"marker": "o", **style(name)})
    left.set_xscale("log", base=2)
    left.set_xticks(sorted({r["samples"] for r in report["results"]}))
    left.get_xaxis().set_major_formatter(plt.matplotlib.ticker.ScalarFormatter())
    left.set_xlabel("samples per pixel")
    left.set_ylabel("device time per frame (ms)")
    size = f"{report['results'][0]['width']}x{report['results'][0]['height']}"
    left.set_title(f"Fig. 5 on {report['machine']['device']}, {size}")
    for name, p in report["path"].items():
        right.plot([f["frame"] for f in p["frames"]], [f["device_ms_median"] for f in p["frames"]],
                   **{"marker": "o", **style(name)},
                   label=f"{name} (swing {_fmt(p['swing']['max_over_min'], '.2f')})")
    right.set_xlabel("frame along the path (flying toward a column)")
    right.set_ylabel("device time (ms)")
    right.set_title("performance swings")
    plot_pareto(middle, report["results"], "device_ms_median", "rmse",
                xlabel=f"device time per frame at {size} (ms)")
    if traffic:
        plot_pareto(axes[3], report["results"], "dram_bytes_per_pixel", "rmse", what="memory traffic",
                    xlabel=f"modelled DRAM bytes per pixel, all passes ({traffic['preset']}, "
                           f"{traffic['size'][0]}x{traffic['size'][1]})")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    return fig
