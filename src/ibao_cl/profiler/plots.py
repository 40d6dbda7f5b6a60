"""PNG plots of profiler reports (matplotlib, no display needed)."""

from __future__ import annotations

import os

import numpy as np

from ..plotting import pyplot, save_figure, style


def _bin_centres(report: dict) -> np.ndarray:
    return np.array([np.sqrt(b["depth_lo"] * b["depth_hi"]) for b in report["by_depth"]])


def _column(report: dict, key: str) -> np.ndarray:
    return np.array([np.nan if b[key] is None else b[key] for b in report["by_depth"]], dtype=float)


def _finish(fig, path: str | os.PathLike, title: str, gridded=()) -> None:
    """The end of every plot: a grid and a legend on each of ``gridded``, the title, a tight layout, the file."""
    for ax in gridded:
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def plot_depth_bins(reports: dict, path: str | os.PathLike, *, title: str = "") -> None:
    """Footprint, L1 hit rate and DRAM bytes per pixel against view depth, one line per method."""
    plt = pyplot()
    from matplotlib import ticker

    panels = (("footprint_texels", "sampling footprint (texels)", True),
              ("l1_hit_rate", "L1 hit rate", False),
              ("dram_bytes_per_pixel", "DRAM bytes / pixel", False))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, (key, label, log) in zip(axes, panels):
        for method, report in reports.items():
            ax.plot(_bin_centres(report), _column(report, key), label=method, **{"marker": "o", **style(method)})
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("view depth (world units)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    _finish(fig, path, title)


def plot_reuse(reports: dict, path: str | os.PathLike, *, title: str = "") -> None:
    """Reuse-distance histograms (log2 bins) and the miss ratio they imply against L1 capacity."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4))
    for method, report in reports.items():
        reuse = report["overall"].get("reuse")
        if not reuse:
            continue
        hist = reuse["histogram"]
        lo = np.array([max(b["lo"], 0.5) for b in hist["bins"]], dtype=float)
        share = np.array([b["count"] for b in hist["bins"]], dtype=float) / max(hist["accesses"], 1)
        left.step(lo, share, where="post", label=f"{method} (cold {hist['cold'] / max(hist['accesses'], 1):.0%})")
        curve = reuse["miss_ratio_curve"]
        right.plot(curve["capacity_lines"], curve["miss_ratio"], label=method, **{"marker": ".", **style(method)})
    left.set_xscale("log", base=2)
    left.set_xlabel("LRU reuse distance (distinct lines, log2 bins)")
    left.set_ylabel("fraction of L1 accesses")
    right.set_xscale("log", base=2)
    right.set_xlabel("fully associative LRU capacity (lines)")
    right.set_ylabel("miss ratio")
    _finish(fig, path, title, (left, right))


def plot_path(paths: dict, path: str | os.PathLike, *, title: str = "") -> None:
    """Measured kernel time and simulated L1 misses per frame along a fly-through."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for method, prof in paths.items():
        frames = prof.frames
        x = [f["frame"] for f in frames]
        top.plot(x, [f["kernel_ms"]["median_ms"] for f in frames], label=method, **{"marker": "o", **style(method)})
        bottom.plot(x, [f["l1_misses"] for f in frames], label=method, **{"marker": "o", **style(method)})
    top.set_ylabel("kernel time (ms, median)")
    bottom.set_ylabel("simulated L1 misses / frame")
    bottom.set_xlabel("frame along the path (toward the column)")
    _finish(fig, path, title, (top, bottom))
