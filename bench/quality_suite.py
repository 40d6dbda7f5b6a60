"""The quality suite: every method against 1024-ray references on procedural and real scenes.

Scenes (world units are metres, +y up)
--------------------------------------
* the procedural scenes of :mod:`ibao_cl.scenes` (``nave``, ``spheres``,
  ``stairs``, ``crease``), one view each: their default pose;
* ``living-room`` and ``study``: furnished rooms of :mod:`ibao_cl.bench.rooms`
  (a sofa against the wall, tables and chairs on thin legs, bookshelves with
  books, a cabinet on feet, stacked boxes, cups), four views each
  (:data:`FURNISHED_VIEWS`: ``across``, ``diagonal``, ``low``, ``close``);
* ``sponza``: Marko Dabrovic's Sponza atrium (about 35 x 16 x 16 m) as the file
  has it;
* ``monastery``: a monastery courtyard (halls, stairs, railings, roofs; about
  125 x 30 x 120 m, an exterior) as the file has it;
* ``bunny-room`` and ``dragon-room``: the Stanford bunny and dragon, turned +y
  up and scaled to :data:`MODEL_HEIGHT` (1 m) tall, standing on the floor of a
  closed 5 x 5 x 2.6 m room of boxes, centred on x = 0 with their back
  :data:`WALL_GAP` (5 cm) in front of the back wall.

Every real scene has three views (:data:`ROOM_VIEWS`, :data:`SPONZA_VIEWS`, :data:`MONASTERY_VIEWS`):
``near`` (a contact region about 1-2 m away), ``mid`` (the whole object or
an arcade) and ``far`` (a low camera across the scene, the floor seen
grazing).  The real meshes are not shipped: ``--shared DIR`` or
``$IBAO_CL_SHARED`` names a folder whose ``scenes/`` holds ``sponza.obj.zip``
(Dabrovic's Sponza atrium), ``stanford-bunny.obj.zip`` and
``dragon_decimated.ply`` (the Stanford bunny and a decimated Stanford dragon)
and ``samurai_monastry.obj.zip`` (the courtyard, from pybullet's data);
without it, or where a file is missing, the real scenes are skipped with a
message.

Measurement
-----------
Per view: the Embree G-buffer (depth and normals) at 320 x 180 and a
reference of 1024 cosine-weighted rays per pixel (seed 0) for each radius in
:data:`RADII` (0.5 and 1 m), cached as ``.npy`` files (:func:`cached_reference`).
Per (method, scene, view, radius, samples): r, RMSE, SSIM, gradient RMSE,
noise and bias from :func:`ibao_cl.metrics.compare` over the pixels with
geometry.  A method is a name from :data:`ibao_cl.methods.METHODS` (at the
library's defaults) or any callable
``run(depth, camera, normals, *, radius, samples, device, **params)``;
``params`` are passed through, so a tuner can score any setting.

Split
-----
Defaults are tuned on :data:`SPLIT` ``["tune"]`` (the procedural scenes,
Sponza and the living room) and reported on ``["eval"]`` (the scanned bunny
and dragon in the room, the study and the monastery: organic shapes,
furniture and an exterior no default was chosen on).  Each side holds a
furnished room and a real mesh of architecture.
:func:`tuning_figures` and :func:`evaluation_figures` summarise each set
apart: per method, radius and sample count the mean over views within each
scene, then over scenes (each scene counts once).

Command line (from the repository root)::

    python bench/quality_suite.py [--shared DIR] [--cache DIR] [--size 320x180] [--rays 1024]
                                  [--radii 0.5,1] [--samples 8,16,32] [--scenes a,b] [--out suite.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from ibao_cl import metrics
from ibao_cl.bench import rooms
from ibao_cl.camera import Camera, crop_guard, look_at
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.methods import METHODS as REGISTRY
from ibao_cl.methods import method as lookup_method
from ibao_cl.quality import cache_dir
from ibao_cl.reference import reference_ao
from ibao_cl.scenes import builtin, load

ENV_SHARED = "IBAO_CL_SHARED"

SIZE = (320, 180)
RAYS = 1024
SEED = 0
RADII = (0.5, 1.0)
SAMPLES = (8, 16, 32)
METHODS = tuple(REGISTRY)  #: every registered method (ssao-raw, ssao, ibao), at its defaults
FIGURES = ("r", "rmse", "ssim", "gradient_rmse", "noise", "bias")

PROCEDURAL = ("nave", "spheres", "stairs", "crease")
#: Furnished rooms (bench/rooms.py): procedural too, so always there.
FURNISHED = tuple(rooms.ROOMS)
REAL = ("sponza", "bunny-room", "dragon-room", "monastery")
#: Fixed split of *scenes*: defaults are chosen on "tune" and reported on "eval"; each side has a
#: furnished room and a real mesh of architecture.
SPLIT = {"tune": (*PROCEDURAL, "sponza", "living-room"),
         "eval": ("bunny-room", "dragon-room", "study", "monastery")}

# The model rooms: interior x, z in [-ROOM_HALF, ROOM_HALF], y in [0, ROOM_HEIGHT]; walls rooms.WALL thick.
ROOM_HALF, ROOM_HEIGHT = 2.5, 2.6
MODEL_HEIGHT = 1.0  #: models are scaled to this height (m)
WALL_GAP = 0.05  #: gap between a model's back and the back wall z = -ROOM_HALF (m)
FOV_Y_DEG = 60.0


# --------------------------------------------------------------------------- scenes


@dataclass(frozen=True)
class View:
    """A camera pose: ``look_at(eye, target)``, or the scene's own ``pose`` when given."""

    name: str
    eye: tuple = ()
    target: tuple = ()
    pose: np.ndarray | None = field(default=None, compare=False, repr=False)

    def matrix(self) -> np.ndarray:
        return look_at(self.eye, self.target) if self.pose is None else np.asarray(self.pose, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class SuiteScene:
    """A mesh in metres with its views; ``digest`` identifies the geometry (cache keys)."""

    name: str
    mesh: trimesh.Trimesh
    views: tuple
    source: str  #: "procedural" or the mesh file's name
    fov_y_deg: float = FOV_Y_DEG
    digest: str = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "digest", mesh_digest(self.mesh))

    def camera(self, size) -> Camera:
        return Camera.from_fov(int(size[0]), int(size[1]), self.fov_y_deg)


#: Views of the bunny and dragon rooms.  The bunny spans x in [-0.50, 0.50], z in [-2.45, -1.67]; the
#: dragon x in [-0.62, 0.62], z in [-2.45, -1.90]; both y in [0, 1].
ROOM_VIEWS = (
    View("near", eye=(0.9, 0.45, -0.9), target=(0.25, 0.08, -1.9)),  # feet on the floor, 1.3 m away
    View("mid", eye=(1.3, 1.1, -0.4), target=(0.0, 0.4, -2.1)),  # the whole model, floor and wall, 2.3 m away
    View("far", eye=(-1.4, 0.3, 1.4), target=(0.2, 0.3, -2.2)),  # across the room, the floor grazing, 4 m away
)
#: Views of Sponza (court floor at y = 0.09, ground-floor columns at x = ±2.3, ±6.6, ±11.1, z = ±2.5).
SPONZA_VIEWS = (
    View("near", eye=(-1.2, 0.6, -1.2), target=(-2.3, 0.2, -2.5)),  # a column base on the floor, 1.8 m away
    View("mid", eye=(-8.0, 1.6, 1.0), target=(4.0, 2.5, -1.5)),  # the arcade along the court
    View("far", eye=(-14.0, 0.5, 0.0), target=(10.0, 1.0, 0.0)),  # the whole court, the floor grazing
)
#: Each model's rotation to +y up: the bunny's file is y up; the dragon's is z up with its length along y.
MODEL_ROTATIONS = {
    "bunny": np.eye(3),
    "dragon": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),  # (x, y, z) -> (y, z, x)
}
#: Views of the monastery courtyard (floor at y = 1.7, a sunken circle of about 12 m radius at the centre
#: with a railing, halls at z = +-20..30, a wall about 6.6 m high around x in [-38, 30], z in [-38, 38]).
MONASTERY_VIEWS = (
    View("near", eye=(13.0, 3.3, 6.0), target=(8.0, 0.8, 2.0)),  # the railing and steps of the circle
    View("mid", eye=(10.0, 3.4, 5.0), target=(0.0, 4.0, 22.0)),  # a hall's front, its terrace and stairs
    View("far", eye=(22.0, 2.4, -12.0), target=(-20.0, 3.0, 12.0)),  # across the courtyard, the floor grazing
)
#: The real scenes used as their files have them (no room around them), and their views.
ARCHITECTURE_VIEWS = {"sponza": SPONZA_VIEWS, "monastery": MONASTERY_VIEWS}
#: Views of the furnished rooms (bench/rooms.py): standing across the room, from a corner, a seated
#: eye below the table tops, and about a metre from contacts under and behind the furniture.
FURNISHED_VIEWS = {
    "living-room": (
        View("across", eye=(0.3, 1.6, 2.1), target=(-0.2, 0.5, -1.5)),
        View("diagonal", eye=(2.3, 1.7, 2.0), target=(-1.0, 0.4, -1.0)),
        View("low", eye=(1.2, 0.7, 1.3), target=(-0.3, 0.3, -1.2)),
        View("close", eye=(0.9, 0.6, 0.5), target=(-0.4, 0.15, -1.6)),
    ),
    "study": (
        View("across", eye=(1.6, 1.6, 1.6), target=(-0.5, 0.5, -1.2)),
        View("diagonal", eye=(-1.7, 1.7, 1.6), target=(0.8, 0.4, -1.0)),
        View("low", eye=(1.3, 0.6, 0.2), target=(-0.4, 0.3, -1.6)),
        View("close", eye=(0.9, 0.9, 0.5), target=(1.6, 0.1, 1.5)),
    ),
}
MESH_FILES = {"sponza": "sponza.obj.zip", "bunny": "stanford-bunny.obj.zip", "dragon": "dragon_decimated.ply",
              "monastery": "samurai_monastry.obj.zip"}


def shared_dir(shared: str | os.PathLike | None = None) -> Path | None:
    """The folder holding the real meshes' ``scenes/``: ``shared``, else ``$IBAO_CL_SHARED``, else None."""
    chosen = shared or os.environ.get(ENV_SHARED)
    return Path(chosen) if chosen else None


def mesh_digest(mesh: trimesh.Trimesh) -> str:
    """SHA-256 of the vertices and faces: changes with the mesh file and with the placement."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()


def room() -> list:
    """Floor, ceiling and four walls: slabs rooms.WALL thick around the 5 x 5 x 2.6 m interior."""
    return rooms.shell(ROOM_HALF, ROOM_HALF, ROOM_HEIGHT)


def standing(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    """``mesh`` turned +y up, scaled to MODEL_HEIGHT, centred on x = 0, on y = 0, WALL_GAP off the back wall."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64) @ rotation.T
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    vertices = (vertices - lo) * (MODEL_HEIGHT / (hi[1] - lo[1]))
    size = vertices.max(axis=0)
    vertices += (-size[0] / 2, 0.0, -ROOM_HALF + WALL_GAP)
    return trimesh.Trimesh(vertices, mesh.faces, process=False)


def model_room(name: str, folder: Path) -> SuiteScene:
    model = standing(load(folder / MESH_FILES[name]), MODEL_ROTATIONS[name])
    return SuiteScene(f"{name}-room", rooms.concatenate([*room(), model]), ROOM_VIEWS, MESH_FILES[name])


def procedural(name: str) -> SuiteScene:
    scene = builtin(name)
    return SuiteScene(name, scene.mesh, (View("default", pose=scene.pose),), "procedural", scene.fov_y_deg)


def build_scene(name: str, folder: Path) -> SuiteScene:
    """The suite scene ``name`` (real ones read from ``folder``, the shared ``scenes/`` folder)."""
    if name in PROCEDURAL:
        return procedural(name)
    if name in FURNISHED:
        return SuiteScene(name, rooms.ROOMS[name](), FURNISHED_VIEWS[name], "procedural")
    if name in ARCHITECTURE_VIEWS:
        return SuiteScene(name, load(folder / MESH_FILES[name]), ARCHITECTURE_VIEWS[name], MESH_FILES[name])
    if name.endswith("-room") and name[: -len("-room")] in MODEL_ROTATIONS:
        return model_room(name[: -len("-room")], folder)
    raise ValueError(f"unknown suite scene {name!r}; choose from {', '.join(PROCEDURAL + FURNISHED + REAL)}")


def missing_files(name: str, folder: Path | None) -> list[Path]:
    """The mesh files scene ``name`` needs that are not in ``folder`` (all of them without a folder)."""
    base = name[: -len("-room")] if name.endswith("-room") else name
    if base not in MESH_FILES:
        return []
    needed = Path(MESH_FILES[base]) if folder is None else folder / MESH_FILES[base]
    return [needed] if folder is None or not needed.is_file() else []


def scenes(names=None, *, shared=None, log=print) -> list[SuiteScene]:
    """The suite's scenes (default: all); real ones whose mesh is missing are skipped with a message."""
    root = shared_dir(shared)
    folder = root / "scenes" if root is not None else None
    out = []
    for name in names or (*PROCEDURAL, *FURNISHED, *REAL):
        missing = missing_files(name, folder)
        if missing:
            log(f"quality suite: skipping {name}: {', '.join(map(str, missing))} not found "
                f"(--shared DIR or ${ENV_SHARED} names the folder holding scenes/)")
            continue
        out.append(build_scene(name, folder))
    return out


def split_of(scene: str) -> str:
    """``"tune"`` or ``"eval"``: the set of :data:`SPLIT` that holds ``scene``."""
    for which, members in SPLIT.items():
        if scene in members:
            return which
    raise ValueError(f"scene {scene!r} is in neither set of the split")


# --------------------------------------------------------------------------- cases and references


@dataclass(frozen=True, eq=False)
class Case:
    """One view of one scene at one radius: the method's inputs and the reference.

    With a guard band, ``camera``, ``depth`` and ``normals`` are the wider
    view the methods run on and ``guard`` the rows and columns they drop;
    ``mask`` and ``reference`` are of the view itself.
    """

    scene: str
    view: str
    split: str
    radius: float
    camera: Camera
    depth: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    reference: np.ndarray
    guard: tuple = (0, 0)

    @property
    def keywords(self) -> dict:
        """The keywords a method call on this case takes beyond radius and samples (the guard, if any)."""
        return {"guard": self.guard} if self.guard != (0, 0) else {}

    @property
    def view_depth(self) -> np.ndarray:
        """The depth of the view itself (without the guard band)."""
        return crop_guard(self.depth, self.guard)


def reference_path(cache: Path, scene: SuiteScene, view: View, size, radius: float, rays: int,
                   seed: int = SEED) -> Path:
    """Cache file of a reference; the name holds scene, view, size, radius and rays, the hash the rest.

    The hash covers the mesh geometry (its file and its placement), the pose,
    the field of view and the seed, so that any change traces again.
    """
    digest = hashlib.sha256(scene.digest.encode())
    digest.update(np.ascontiguousarray(view.matrix(), dtype=np.float64).round(12).tobytes())
    digest.update(repr((scene.fov_y_deg, seed)).encode())
    width, height = size
    return cache / (f"{scene.name}-{view.name}-{width}x{height}-R{radius:g}-rays{rays}-"
                    f"{digest.hexdigest()[:16]}.npy")


def cached_reference(cache: Path, scene: SuiteScene, view: View, size, radius: float, rays: int, *,
                     gbuffer=None, seed: int = SEED) -> np.ndarray:
    """The reference AO of one view from the cache, or ray-traced and stored (atomically)."""
    path = reference_path(cache, scene, view, size, radius, rays, seed)
    if path.exists():
        return np.load(path)
    ao = reference_ao(scene.mesh, scene.camera(size), view.matrix(), radius=radius, rays=rays, seed=seed,
                      gbuffer=gbuffer)
    cache.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(f".{os.getpid()}.tmp.npy")
    np.save(temporary, ao)
    os.replace(temporary, path)
    return ao


def default_cache() -> Path:
    """``references/`` under :func:`ibao_cl.quality.cache_dir` (``$IBAO_CL_CACHE`` or ``~/.cache/ibao_cl``)."""
    return cache_dir() / "references"


def build_cases(suite_scenes, *, size=SIZE, radii=RADII, rays=RAYS, cache=None, log=None,
                guard_band: float = 0.0) -> list[Case]:
    """Every (scene, view, radius) case, references from the cache or traced (``log`` reports those).

    ``guard_band``: the fraction of each side rendered beyond every edge for
    the methods (:meth:`ibao_cl.Camera.with_guard_band`); the references
    are of the view itself, the same files as without a band.
    """
    cache = default_cache() if cache is None else Path(cache)
    cases = []
    for scene in suite_scenes:
        camera = scene.camera(size)
        wide, guard = camera.with_guard_band(guard_band)
        for view in scene.views:
            wide_gbuffer = render_gbuffer(scene.mesh, wide, view.matrix())
            gbuffer = wide_gbuffer.cropped(guard, camera)
            for radius in radii:
                start = time.perf_counter()
                cached = reference_path(cache, scene, view, size, radius, rays).exists()
                reference = cached_reference(cache, scene, view, size, radius, rays, gbuffer=gbuffer)
                if log and not cached:
                    log(f"reference {scene.name}/{view.name} R={radius:g}: {time.perf_counter() - start:.1f} s")
                cases.append(Case(scene.name, view.name, split_of(scene.name), float(radius), wide,
                                  wide_gbuffer.depth, wide_gbuffer.normals, gbuffer.mask, reference, guard))
    return cases


# --------------------------------------------------------------------------- methods and figures

def runner(method) -> Callable:
    """A callable ``run(depth, camera, normals, *, radius, samples, device, **params)`` for ``method``.

    ``method`` is a name of :data:`ibao_cl.methods.METHODS` (its
    ``Method.run``: the library function with the keywords the method fixes,
    at the defaults unless ``params`` override them) or already such a
    callable.
    """
    if callable(method):
        return method
    registered = lookup_method(method)

    def run(depth, camera, normals, *, radius, samples, device=None, **params):
        return registered.run(depth, camera, normals, radius=radius, samples=samples, device=device, **params)

    return run


def score_case(ao: np.ndarray, case: Case) -> dict:
    figures = metrics.compare(ao, case.reference, valid=case.mask)
    return {k: figures[k] for k in FIGURES}


def score(method, cases, *, samples=SAMPLES, device=None, params: dict | None = None, name=None) -> list[dict]:
    """One row per (case, sample count): method, scene, view, split, radius, samples and :data:`FIGURES`.

    ``method`` goes through :func:`runner`; ``params`` are its keyword
    overrides; ``name`` labels the rows (default: the method's name).
    """
    run, params = runner(method), params or {}
    label = name or (method if isinstance(method, str) else getattr(method, "__name__", "method"))
    # A reference method (the ray-march limit) ignores the sample count: one run per case.
    once = isinstance(method, str) and lookup_method(method).reference
    rows = []
    for case in cases:
        ao = None
        for n in samples:
            if ao is None or not once:
                ao = run(case.depth, case.camera, case.normals, radius=case.radius, samples=int(n),
                         device=device, **case.keywords, **params)
            rows.append({"method": label, "scene": case.scene, "view": case.view, "split": case.split,
                         "radius": case.radius, "samples": int(n), **score_case(ao, case)})
    return rows


def run_suite(cases, *, methods=METHODS, samples=SAMPLES, device=None) -> list[dict]:
    """Rows of every method of ``methods`` (names at their defaults) over every case."""
    return [row for m in methods for row in score(m, cases, samples=samples, device=device)]


def finite_mean(values) -> float:
    """Mean of the finite values (NaN if none: e.g. noise where no pixel is smooth)."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def scene_mean(rows) -> dict:
    """Mean figures of ``rows``: over views within each scene, then over scenes (NaNs left out)."""
    by_scene = {}
    for row in rows:
        by_scene.setdefault(row["scene"], []).append(row)
    means = [{k: finite_mean([r[k] for r in group]) for k in FIGURES} for group in by_scene.values()]
    return {k: finite_mean([m[k] for m in means]) for k in FIGURES} if means else {}


def summarise(rows) -> dict:
    """``{method: {radius: {samples: figures}}}``, each the :func:`scene_mean` of its rows."""
    groups = {}
    for row in rows:
        groups.setdefault((row["method"], row["radius"], row["samples"]), []).append(row)
    out = {}
    for (method, radius, n), group in groups.items():
        out.setdefault(method, {}).setdefault(radius, {})[n] = scene_mean(group)
    return out


def tuning_figures(rows) -> dict:
    """:func:`summarise` of the rows on the tuning scenes only."""
    return summarise([r for r in rows if r["split"] == "tune"])


def evaluation_figures(rows) -> dict:
    """:func:`summarise` of the rows on the evaluation scenes only (empty without the shared meshes)."""
    return summarise([r for r in rows if r["split"] == "eval"])


# --------------------------------------------------------------------------- tables


DIGITS = {"gradient_rmse": 4, "noise": 4}  #: decimals in the tables (3 for the others)


def fmt(x: float, digits: int = 3) -> str:
    return "–" if not np.isfinite(x) else (f"{x:+.{digits}f}" if x < 0 else f"{x:.{digits}f}")


def method_label(name: str) -> str:
    try:
        return lookup_method(name).label
    except ValueError:
        return name


def summary_table(summary: dict, *, radius: float = 1.0, samples: int = 16) -> str:
    """Per method at one radius and sample count: r, RMSE, SSIM, gradient RMSE, noise, bias."""
    rows = ["| method | r | RMSE | SSIM | gradient RMSE | noise | bias |", "|---|---:|---:|---:|---:|---:|---:|"]
    for method, by_radius in summary.items():
        f = by_radius.get(radius, {}).get(samples)
        if f:
            cells = [fmt(f[k], DIGITS.get(k, 3)) for k in FIGURES]
            rows.append(f"| {method_label(method)} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def view_table(rows, *, radius: float = 1.0, samples: int = 16, split: str | None = None) -> str:
    """One line per (scene, view): each method's RMSE / gradient RMSE / bias."""
    chosen = [r for r in rows if r["radius"] == radius and r["samples"] == samples
              and (split is None or r["split"] == split)]
    methods = list(dict.fromkeys(r["method"] for r in chosen))
    head = "| scene | view | " + " | ".join(f"{method_label(m)} RMSE / grad / bias" for m in methods) + " |"
    out = [head, "|---|---|" + "---|" * len(methods)]
    for scene, view in dict.fromkeys((r["scene"], r["view"]) for r in chosen):
        cells = []
        for m in methods:
            f = next(r for r in chosen if (r["method"], r["scene"], r["view"]) == (m, scene, view))
            cells.append(f"{fmt(f['rmse'])} / {fmt(f['gradient_rmse'])} / {fmt(f['bias'])}")
        out.append(f"| {scene} | {view} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def views_text(suite_scenes) -> str:
    """The split and every view's camera, as Markdown lines."""
    lines = []
    for scene in suite_scenes:
        poses = "; ".join(f"{v.name}: eye {v.eye} → {v.target}" if v.pose is None else f"{v.name}: the scene's pose"
                          for v in scene.views)
        lines.append(f"- `{scene.name}` ({split_of(scene.name)}, {scene.source}): {poses}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- contact sheets

#: The views and methods of the README's contact sheets (``--sheets``).
SHEET_VIEWS = ("nave/default", "sponza/mid", "bunny-room/near", "study/low")
SHEET_METHODS = ("ssao", "hbao", "gtao", "vbao", "ibao", "ssrt")


def write_sheets(cases, folder: Path, *, views=SHEET_VIEWS, methods=SHEET_METHODS, radius: float = 1.0,
                 samples: int = 16, device=None) -> list[Path]:
    """A contact sheet (:func:`ibao_cl.quality.contact_sheet`) per chosen ``scene/view`` at ``radius``."""
    from types import SimpleNamespace

    from ibao_cl.quality import Evaluation, contact_sheet

    written = []
    for case in cases:
        if f"{case.scene}/{case.view}" not in views or case.radius != radius:
            continue
        images = {(m, samples): runner(m)(case.depth, case.camera, case.normals, radius=radius, samples=samples,
                                          device=device, **case.keywords) for m in methods}
        evaluation = Evaluation(case.camera, SimpleNamespace(depth=case.view_depth), case.reference, images, [])
        path = folder / f"sheet-{case.scene}-{case.view}.png"
        folder.mkdir(parents=True, exist_ok=True)
        title = f"{case.scene} / {case.view} ({case.split} scene), R = {radius:g} m, {samples} samples"
        contact_sheet(evaluation, path, samples=samples, title=title)
        written.append(path)
    return written


# --------------------------------------------------------------------------- command line


def number_list(text: str, kind=float) -> tuple:
    return tuple(kind(v) for v in text.split(",") if v)


def parse_size(text: str) -> tuple:
    width, height = text.lower().split("x")
    return int(width), int(height)


def input_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options that choose the scenes, references and device (shared with studies/tune.py)."""
    parser.add_argument("--shared", default=None, help=f"folder whose scenes/ holds the real meshes (default ${ENV_SHARED}; without it they are skipped)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="reference cache (default ~/.cache/ibao_cl/references)")
    parser.add_argument("--size", type=parse_size, default=SIZE, help="WxH (default 320x180)")
    parser.add_argument("--rays", type=int, default=RAYS, help="reference rays per pixel (default 1024)")
    parser.add_argument("--scenes", type=lambda t: tuple(t.split(",")), default=None, help="a subset, comma-separated")
    parser.add_argument("--device", default="pocl", help="OpenCL device name substring (default pocl)")
    parser.add_argument("--guard-band", type=float, default=0.0, metavar="F",
                        help="render each view wider by F of each side for the methods, sampled but not scored "
                             "(default 0: no band)")
    return parser


def main(argv=None) -> None:
    parser = input_arguments(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]))
    parser.add_argument("--radii", type=number_list, default=RADII, help="AO radii in metres (default 0.5,1)")
    parser.add_argument("--samples", type=lambda t: number_list(t, int), default=SAMPLES, help="default 8,16,32")
    parser.add_argument("--out", type=Path, default=None, help="JSON file of every row")
    parser.add_argument("--sheets", type=Path, default=None,
                        help=f"also write contact sheets of {', '.join(SHEET_VIEWS)} (R = 1, 16 samples) here")
    args = parser.parse_args(argv)
    from ibao_cl import Runtime

    start = time.perf_counter()
    suite_scenes = scenes(args.scenes, shared=args.shared, log=lambda m: print(m, file=sys.stderr))
    cases = build_cases(suite_scenes, size=args.size, radii=args.radii, rays=args.rays, cache=args.cache,
                        log=lambda m: print(m, file=sys.stderr), guard_band=args.guard_band)
    inputs_s = time.perf_counter() - start
    rows = run_suite(cases, samples=args.samples, device=Runtime(args.device))
    seconds = {"inputs_s": inputs_s, "total_s": time.perf_counter() - start}
    radius, n = max(args.radii), 16 if 16 in args.samples else args.samples[0]
    for title, summary in (("evaluation", evaluation_figures(rows)), ("tuning", tuning_figures(rows))):
        print(f"## {title} scenes, R = {radius:g}, {n} samples\n\n{summary_table(summary, radius=radius, samples=n)}\n")
    print(f"## per view, R = {radius:g}, {n} samples\n\n{view_table(rows, radius=radius, samples=n)}\n")
    print(f"{len(cases)} cases, {len(rows)} rows; inputs {inputs_s:.0f} s, total {seconds['total_s']:.0f} s")
    if args.sheets:
        for path in write_sheets(cases, args.sheets, device=Runtime(args.device)):
            print(f"contact sheet: {path}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"seconds": seconds, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
