"""Quality of the methods against the ray-traced reference: figures, a cache, the contact sheet.

:func:`evaluate` renders one view of a scene, computes (or loads from the
cache) its reference AO, runs each method at each sample count and scores it
with :mod:`ibao_cl.metrics`.  :func:`contact_sheet` draws the images and
their signed errors side by side.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import metrics
from .camera import Camera
from .gbuffer import GBuffer, render_gbuffer
from .methods import method as lookup_method
from .reference import reference_ao
from .plotting import pyplot, save_figure, style

ENV_CACHE = "IBAO_CL_CACHE"


def cache_dir() -> Path:
    """Where references are kept between runs: ``$IBAO_CL_CACHE`` or ``~/.cache/ibao_cl``."""
    root = os.environ.get(ENV_CACHE) or os.path.join(os.path.expanduser("~"), ".cache", "ibao_cl")
    return Path(root)


def _reference_key(mesh, camera: Camera, pose, radius: float, rays: int, seed: int) -> str:
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    digest.update(repr((camera, np.asarray(pose, dtype=np.float64).round(12).tolist(), float(radius), rays, seed))
                  .encode())
    return digest.hexdigest()[:24]


def cached_reference(mesh, camera: Camera, pose, *, radius: float, rays: int = 256, seed: int = 0,
                     gbuffer: GBuffer | None = None, cache: str | os.PathLike | None = None,
                     progress=False) -> np.ndarray:
    """:func:`ibao_cl.reference.reference_ao`, kept on disk under a key of all its inputs."""
    folder = cache_dir() if cache is None else Path(cache)
    path = folder / f"reference-{_reference_key(mesh, camera, pose, radius, rays, seed)}.npy"
    if path.exists():
        return np.load(path)
    ao = reference_ao(mesh, camera, pose, radius=radius, rays=rays, seed=seed, gbuffer=gbuffer, progress=progress)
    folder.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(f".{os.getpid()}.tmp.npy")
    np.save(temporary, ao)
    os.replace(temporary, path)
    return ao


@dataclass
class Evaluation:
    """One view, its reference, and every method's image and figures."""

    camera: Camera
    gbuffer: GBuffer
    reference: np.ndarray
    images: dict  #: (method, samples) -> AO image
    #: one dict per (method, samples): method, samples, rmse, bias, psnr, ssim, r, gradient_rmse, noise, ...
    figures: list


def evaluate(scene, *, size=(640, 360), methods=("ssao-raw", "ssao", "ibao"), samples=(16,), radius=None,
             rays: int = 256, pose=None, device=None, cache=None, progress=False,
             time_repeats: int = 0, guard_band: float = 0.0) -> Evaluation:
    """Score each method at each sample count against the reference on one view of ``scene``.

    Parameters
    ----------
    scene : ibao_cl.scenes.Scene
        Mesh, default pose and suggested radius.
    size : (int, int)
        Width and height in pixels.
    methods : sequence of str
        Names from :data:`ibao_cl.methods.METHODS`.
    samples : sequence of int
        Sample counts per method.
    radius : float, optional
        AO radius in world units (default ``scene.radius``).
    rays : int
        Rays per pixel of the reference (256 converge to about 0.006 RMSE).
    pose : (4, 4) array, optional
        World-to-view matrix (default ``scene.pose``).
    time_repeats : int
        With ``> 0``, each figure also gets ``device_ms``: the median device
        time of the method's passes on the resident frame (OpenCL events,
        after one warm-up run), over this many runs.
    guard_band : float
        Fraction of each image side rendered beyond every edge and sampled
        as occluders (:meth:`ibao_cl.Camera.with_guard_band`); the images,
        the reference and the figures are of the view itself.  Timings are
        of the wider frame.
    """
    radius = scene.radius if radius is None else float(radius)
    pose = scene.pose if pose is None else pose
    camera = scene.camera(*size)
    wide, guard = camera.with_guard_band(guard_band)
    wide_gb = render_gbuffer(scene.mesh, wide, pose)
    gb = wide_gb.cropped(guard, camera)
    reference = cached_reference(scene.mesh, camera, pose, radius=radius, rays=rays, gbuffer=gb, cache=cache,
                                 progress=progress)
    valid = np.isfinite(gb.depth)
    images, figures = {}, []
    for name in methods:
        m = lookup_method(name)
        for n in samples:
            ao = m.run(wide_gb.depth, wide, wide_gb.normals, radius=radius, samples=int(n), device=device,
                       guard=guard)
            images[(m.name, int(n))] = ao
            figures.append({"method": m.name, "samples": int(n), **metrics.compare(ao, reference, valid=valid)})
    if time_repeats > 0:
        times = _device_ms([(f["method"], f["samples"]) for f in figures], wide_gb, wide, radius, device,
                           time_repeats)
        for figure, ms in zip(figures, times):
            figure["device_ms"] = ms
    return Evaluation(camera, gb, reference, images, figures)


def _device_ms(points: list, gb, camera: Camera, radius: float, device, repeats: int) -> list[float]:
    """Median device milliseconds of each ``(method, samples)`` point's passes on the view, as its library
    call enqueues them: one warm-up run each, then ``repeats`` rounds that run every point once, so that a
    slow stretch of a shared machine falls on every point alike (as the bench times them)."""
    from .frame import upload_frame
    from .timing import measure_interleaved

    frame = upload_frame(gb.depth, camera, gb.normals, device=device, tag="quality:timing")
    out = frame.runtime.buffer("quality:timing:out", frame.shape.padded_pixels * 4)
    pipelines = [lookup_method(name).pipeline(frame, {"radius": radius, "samples": n}, out) for name, n in points]
    return [timing.median_ms for timing in measure_interleaved(pipelines, repeats=repeats)]


def pareto_front(points: list[dict], cost: str, error: str) -> set[tuple[str, int]]:
    """``(method, samples)`` of the points no other point beats on both ``cost`` and ``error`` (lower is better)."""
    valid = [p for p in points if p.get(cost) is not None and p.get(error) is not None]
    front = set()
    for p in valid:
        dominated = any(q[cost] <= p[cost] and q[error] <= p[error] and (q[cost] < p[cost] or q[error] < p[error])
                        for q in valid)
        if not dominated:
            front.add((p["method"], p["samples"]))
    return front


def plot_pareto(ax, points: list[dict], cost: str, error: str, *, xlabel: str, what: str = "time") -> None:
    """RMSE against a cost (time, or ``what`` else), one line per method through its sample counts; the
    Pareto front ringed."""
    front = pareto_front(points, cost, error)
    for name in dict.fromkeys(p["method"] for p in points):
        rows = sorted((p for p in points if p["method"] == name and p.get(error) is not None), key=lambda p: p[cost])
        if not rows:
            continue
        line, = ax.plot([p[cost] for p in rows], [p[error] for p in rows], label=name,
                        **{"marker": "o", **style(name)})
        for p in rows:
            ax.annotate(str(p["samples"]), (p[cost], p[error]), textcoords="offset points", xytext=(4, 3),
                        fontsize=7, color=line.get_color())
            if (p["method"], p["samples"]) in front:
                ax.plot([p[cost]], [p[error]], marker="o", markersize=11, markerfacecolor="none",
                        markeredgecolor="black", linestyle="none")
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMSE against the ray-traced reference")
    ax.set_title(f"quality against {what} (ringed: the Pareto front; labels: samples)")


def contact_sheet(evaluation: Evaluation, path: str | os.PathLike, *, samples: int | None = None,
                  title: str = "") -> None:
    """The reference and each method's image (top row) over their signed errors (bottom row), as PNG."""
    plt = pyplot()
    keys = [k for k in evaluation.images if samples is None or k[1] == samples]
    columns = 1 + len(keys)
    height, width = evaluation.reference.shape
    scale = 5.0 / width  # inches per pixel: every panel 5 inches wide
    fig, axes = plt.subplots(2, columns, figsize=(columns * width * scale, 2 * height * scale + 0.8),
                             squeeze=False)
    axes[0, 0].imshow(evaluation.reference, cmap="gray", vmin=0, vmax=1)
    axes[0, 0].set_title("reference (ray traced)")
    axes[1, 0].imshow(np.where(np.isfinite(evaluation.gbuffer.depth), np.log(evaluation.gbuffer.depth), np.nan),
                      cmap="viridis")
    axes[1, 0].set_title("log depth")
    shown = None
    for col, key in enumerate(keys, start=1):
        image = evaluation.images[key]
        axes[0, col].imshow(image, cmap="gray", vmin=0, vmax=1)
        axes[0, col].set_title(f"{lookup_method(key[0]).label}, {key[1]} samples")
        shown = axes[1, col].imshow(image - evaluation.reference, cmap="RdBu_r", vmin=-0.5, vmax=0.5)
        axes[1, col].set_title("method - reference")
    for ax in axes.ravel():
        ax.axis("off")
    if shown is not None:
        fig.colorbar(shown, ax=list(axes[1, 1:]), orientation="horizontal", fraction=0.05, pad=0.02,
                     label="signed error (red: too bright)")
    if title:
        fig.suptitle(title)
    save_figure(fig, path, bbox_inches="tight")


def figures_table(figures: list) -> str:
    """A Markdown table of :func:`evaluate`'s figures (gradient RMSE: :func:`ibao_cl.metrics.gradient_rmse`)."""
    timed = all("device_ms" in f for f in figures)
    lines = ["| method | samples | RMSE | bias | SSIM | r | gradient RMSE | noise |" + (" device ms |" if timed else ""),
             "|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if timed else "")]
    for f in figures:
        lines.append(f"| {lookup_method(f['method']).label} | {f['samples']} | {f['rmse']:.4f} | {f['bias']:+.4f} | "
                     f"{f['ssim']:.3f} | {f['r']:.3f} | {f['gradient_rmse']:.4f} | {f['noise']:.4f} |"
                     + (f" {f['device_ms']:.2f} |" if timed else ""))
    return "\n".join(lines)


def pareto_chart(figures: list, path: str | os.PathLike, *, title: str = "") -> None:
    """RMSE against device time of timed figures (:func:`evaluate` with ``time_repeats``), as PNG."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.8))
    plot_pareto(ax, figures, "device_ms", "rmse", xlabel="device time per frame (ms)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)
