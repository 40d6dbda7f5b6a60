"""python -m ibao_cl: render, apply, compare, profile and bench screen-space AO.

Each sub-command is one small function; ``--help`` on any of them lists its
options.  Exit status: 0 done; 2 a user error -- a bad option, a missing or
unwritable file, a size the machine cannot serve, no matching OpenCL device
-- reported as one ``error:`` line on stderr; 1 an internal failure (a kernel
that does not build, a bug), one line too, with a request to report it
(``IBAO_CL_TRACEBACK=1`` shows the traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
from typing import Any, Callable

import numpy as np

from . import methods as registry
from .camera import guard_band_pixels
from .dataset import MAX_IMAGE_CHANNELS
from .errors import DeviceError, InputError, KernelBuildError, NoDeviceError
from .methods import KERNELS, METHODS
from .progress import Progress, started

#: Float formats that keep linear depth (no clipping to [0, 1], +inf for "no surface").
DEPTH_FORMATS = (".exr", ".tif", ".tiff", ".pfm", ".npy")
#: Host bytes per pixel of an AO image on its way out (float32 result, its encoding).
IMAGE_BYTES_PER_PIXEL = 16
#: Device bytes per pixel a resident bench frame holds (depth, normals, surfels, outputs).
FRAME_BYTES_PER_PIXEL = 48


class UsageError(InputError):
    """Bad input on the command line: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (exit status 2, as before)."""

    def error(self, message):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


# ---- argument types ------------------------------------------------------------------

def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, got {text!r}") from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return width, height


def _expecting(parse: Callable[[str], Any], accept: Callable[[Any], bool], expected: str) -> Callable[[str], Any]:
    """An argument type: ``parse(text)`` where it parses and ``accept`` takes the value, else the usage error
    "expected <expected>, got <text>"."""
    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            value = None
        if value is None or not accept(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return convert


_vector = _expecting(lambda text: tuple(float(v) for v in text.split(",")),
                     lambda values: len(values) == 3 and np.isfinite(values).all(), "three finite numbers x,y,z")
#: An integer >= 1 (samples, rays, repeats).
_count = _expecting(int, lambda value: value >= 1, "a positive integer")
#: An integer >= 0 (0: none).
_count_or_zero = _expecting(int, lambda value: value >= 0, "an integer >= 0")
_positive = _expecting(float, lambda value: np.isfinite(value) and value > 0, "a finite number > 0")
_int_list = _expecting(lambda text: [int(v) for v in text.split(",") if v],
                       lambda values: bool(values) and min(values) >= 1, "positive integers like 8,16,32")


def _name_list(text: str, flag: str = "--devices") -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise UsageError(f"{flag} {text!r} names nothing; give comma-separated names")
    return names


# ---- shared pieces ------------------------------------------------------------------

def _scene(args):
    """The Scene named by ``--scene`` (built-in name or mesh file) with ``--eye/--target/--up/--fov``."""
    from . import scenes

    up = getattr(args, "up", None)
    if args.eye is not None or args.target is not None or up is not None:
        _check_view(args.eye, args.target, up)
    if args.scene in scenes.names():
        scene = scenes.builtin(args.scene)
        if args.eye is not None:
            scene = _with_pose(scene, _pose(args.eye, args.target, up))
    else:
        if not os.path.exists(args.scene):
            raise UsageError(f"--scene {args.scene!r} is neither a built-in scene ({', '.join(scenes.names())}) "
                             f"nor an existing mesh file")
        if args.eye is None:
            raise UsageError("a mesh file needs --eye x,y,z and --target x,y,z")
        scene = _mesh_scene(scenes.load(args.scene), os.path.basename(args.scene), args.eye, args.target, up)
    if getattr(args, "fov", None) is not None:
        scene = scenes.Scene(scene.name, scene.mesh, scene.pose, scene.path, args.fov, scene.radius)
    if getattr(args, "radius", None) is not None:
        scene = scenes.Scene(scene.name, scene.mesh, scene.pose, scene.path, scene.fov_y_deg, args.radius)
    return scene


def _radius_text(args, scene) -> str:
    """``radius R`` as the commands print it, saying where a mesh file's default came from."""
    from . import scenes

    text = f"radius {_num(scene.radius)}"
    if getattr(args, "radius", None) is None and args.scene not in scenes.names():
        text += (f" (the default: {scenes.MESH_RADIUS_FRACTION:.0%} of the mesh's bounding-box diagonal; "
                 f"--radius sets it)")
    return text


def _check_view(eye, target, up) -> None:
    """--eye and --target given together, distinct, and not looking along --up (default +y)."""
    if eye is None or target is None:
        raise UsageError("--eye and --target go together" + (", and --up needs both" if up is not None else ""))
    forward = np.subtract(target, eye)
    if not np.linalg.norm(forward) > 0:
        raise UsageError(f"--eye and --target must differ, both are {_vector_text(eye)}")
    up = np.array((0.0, 1.0, 0.0) if up is None else up)
    if not np.linalg.norm(up) > 0:
        raise UsageError("--up must not be 0,0,0")
    if np.linalg.norm(np.cross(forward / np.linalg.norm(forward), up / np.linalg.norm(up))) < 1e-9:
        raise UsageError(f"the view from --eye to --target is parallel to the up vector {_vector_text(up)}; "
                         f"give another with --up, e.g. --up 0,0,-1 for a view straight down")


def _vector_text(values) -> str:
    return ",".join(f"{v:g}" for v in values)


def _pose(eye, target, up):
    from .camera import look_at

    return look_at(eye, target) if up is None else look_at(eye, target, up)


def _with_pose(scene, pose):
    from . import scenes

    return scenes.Scene(scene.name, scene.mesh, pose, scene.path, scene.fov_y_deg, scene.radius)


def _mesh_scene(mesh, name: str, eye, target, up):
    """The scene of a mesh file seen from ``eye``."""
    from . import scenes

    return scenes.from_mesh(mesh, eye=eye, target=target, name=name, **({} if up is None else {"up": up}))


def _write_json(path, data) -> None:
    from .io import atomic_write

    with atomic_write(path) as temporary, open(temporary, "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=1, default=float)
        handle.write("\n")


def _num(value: float) -> str:
    """A float in four significant figures (0.2838932194436898 -> 0.2839)."""
    return f"{value:.4g}"


# ---- output paths and sizes, checked before any work ---------------------------------------

def _check_output_file(path: str, formats, what: str) -> None:
    """``path`` has one of ``formats`` and its folder exists and is writable."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in formats:
        raise UsageError(f"{what} {path!r}: unsupported extension {ext or '(none)'!r}; expected one of "
                         f"{', '.join(formats)}")
    _check_folder_writable(os.path.dirname(path) or ".", path)


def _check_folder_writable(folder: str, path: str) -> None:
    if not os.path.isdir(folder):
        raise UsageError(f"cannot write {path!r}: the folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write {path!r}: the folder {folder!r} is not writable")
    if os.path.isdir(path):
        raise UsageError(f"cannot write {path!r}: it is a folder")


@contextlib.contextmanager
def _output_folder(path: str):
    """Make the folder ``path`` (and missing parents); if the body fails, remove what this made, nothing else."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise UsageError(f"--out {path!r} exists and is not a folder")
    created = _topmost_missing(path)
    os.makedirs(path, exist_ok=True)
    try:
        yield path
    except BaseException:
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise


def _topmost_missing(path: str) -> str | None:
    """The outermost folder of ``path`` that does not exist yet (None if ``path`` exists)."""
    missing, current = None, os.path.abspath(path)
    while not os.path.exists(current):
        missing, parent = current, os.path.dirname(current)
        if parent == current:
            break
        current = parent
    return missing


def _check_memory(what: str, needed: int) -> None:
    from .memory import check_memory

    check_memory(what, needed)


def _banded(size, fraction: float) -> tuple[int, int]:
    """``(width, height)`` of a view of ``size`` with a guard band of ``fraction`` (Camera.with_guard_band)."""
    width, height = size
    gy, gx = guard_band_pixels(width, height, fraction)
    return width + 2 * gx, height + 2 * gy


def _image_bytes(size, rays: int | None, images: int = 1) -> int:
    """Host bytes of a G-buffer (and a reference of ``rays``) at ``size`` and ``images`` AO images."""
    from .memory import gbuffer_bytes, reference_bytes

    width, height = size
    base = gbuffer_bytes(width, height) if rays is None else reference_bytes(width, height, rays)
    return base + width * height * IMAGE_BYTES_PER_PIXEL * images


def _check_device(args, size=None):
    """The OpenCL runtime of ``--device`` (NoDeviceError now, not after the G-buffer), and a frame of ``size`` on it."""
    from .runtime import get_runtime

    rt = get_runtime(args.device)
    if size is not None:
        rt.launch_shape(*size)  # ResourceError beyond the device's buffer limit
    return rt


def _add_scene_options(p, *, size="640x360", up=False) -> None:
    p.add_argument("--scene", default="nave", help="built-in scene (nave, spheres, crease, stairs) or a mesh file")
    p.add_argument("--size", type=_size, default=_size(size), help=f"WxH in pixels (default: {size})")
    p.add_argument("--fov", type=_fov, default=None, help="vertical field of view in degrees (default: the scene's)")
    p.add_argument("--radius", type=_positive, default=None, help="AO radius R in world units (default: the scene's)")
    p.add_argument("--eye", type=_vector, default=None, help="camera position x,y,z (needed for mesh files)")
    p.add_argument("--target", type=_vector, default=None, help="point looked at x,y,z (needed for mesh files)")
    if up:
        p.add_argument("--up", type=_vector, default=None,
                       help="up direction x,y,z of the view from --eye, kept along a mesh's fly-through "
                            "(default 0,1,0; 0,0,1 for z-up meshes; e.g. 0,0,-1 looking down)")


def _fov(text: str) -> float:
    value = _positive(text)
    if value >= 180:
        raise argparse.ArgumentTypeError(f"expected degrees between 0 and 180, got {text!r}")
    return value


def _add_guard_option(p, what: str) -> None:
    p.add_argument("--guard-band", type=_fraction, default=0.0, metavar="F",
                   help=f"render the G-buffer wider by F of each side at the same focal length; the methods sample "
                        f"the band as occluders, {what} the view itself (default 0: no band; 0.15 measured best)")


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction between 0 and 1, got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction between 0 and 1, got {text!r}")
    return value


def _add_device_option(p) -> None:
    p.add_argument("--device", default=None,
                   help="OpenCL device by name substring (default: $IBAO_CL_DEVICE, else a GPU, else PoCL)")


# ---- commands -------------------------------------------------------------------------

def _cmd_devices(args) -> int:
    from .runtime import build_hint, compiler_problems, devices

    problems = compiler_problems()
    for d in devices():
        problem = problems.get(d.label)
        compiler = "builds" if problem is None else f"fails: {problem}"
        print(f"{d.label}  [{d.type}, {d.compute_units} compute units, {d.clock_mhz} MHz, driver {d.driver_version}; "
              f"compiler {compiler}]")
        if problem is not None and build_hint(problem):
            print(f"    {build_hint(problem)}")
    return 0


def _cmd_render(args) -> int:
    """AO of a scene view with one method (or the ray-traced reference) to an image file; its depth to another."""
    width, height = args.size
    rays = args.rays if args.out and args.method == "reference" else None
    banded = _banded(args.size, args.guard_band)
    _check_memory(f"render of {width}x{height}" + (f" with {rays} rays" if rays else ""), _image_bytes(banded, rays))
    _check_render_outputs(args)
    if args.out and rays is None:
        _check_device(args, banded)
    from .gbuffer import render_gbuffer
    from .io import write_image

    scene = _scene(args)
    camera = scene.camera(width, height)
    wide, guard = camera.with_guard_band(args.guard_band)
    wide_gb = render_gbuffer(scene.mesh, wide, scene.pose)
    gb = wide_gb.cropped(guard, camera)
    if args.depth_out:
        write_image(args.depth_out, gb.depth)
        print(f"{args.depth_out}: linear view depth of {scene.name}, {width}x{height} "
              f"(for apply: --fov {_num(scene.fov_y_deg)})")
    if args.out:
        write_image(args.out, _render_ao(args, scene, camera, gb, wide_gb, guard))
        print(f"{args.out}: {args.method} of {scene.name}, {width}x{height}, {_radius_text(args, scene)}, "
              f"fov {_num(scene.fov_y_deg)}")
    return 0


def _check_render_outputs(args) -> None:
    from .io import WRITE_FORMATS

    if not (args.out or args.depth_out):
        raise UsageError("render needs --out (the AO image), --depth-out (the depth map) or both")
    if args.out:
        _check_output_file(args.out, tuple(WRITE_FORMATS), "--out")
    if args.depth_out:
        _check_output_file(args.depth_out, DEPTH_FORMATS, "--depth-out")


def _render_ao(args, scene, camera, gb, wide_gb, guard):
    """The view's AO: a method on the guard-banded G-buffer ``wide_gb`` (cropped by ``guard``), or ray traced."""
    if args.method != "reference":
        return registry.method(args.method).run(wide_gb.depth, wide_gb.camera, wide_gb.normals, radius=scene.radius,
                                                samples=args.samples, device=args.device, guard=guard)
    from .reference import reference_ao

    progress = Progress("reference AO", unit="px")
    ao = reference_ao(scene.mesh, camera, scene.pose, radius=scene.radius, rays=args.rays, gbuffer=gb,
                      progress=progress.callback)
    progress.close()
    return ao


def _camera_from_args(args, shape):
    from .camera import Camera

    height, width = shape
    if args.fov is not None:
        if any(v is not None for v in (args.fx, args.fy, args.cx, args.cy)):
            raise UsageError("give either --fov or --fx/--fy/--cx/--cy, not both")
        return Camera.from_fov(width, height, args.fov)
    if args.fx is None or args.fy is None:
        raise UsageError("the camera needs --fov F, or --fx and --fy (with optional --cx --cy)")
    cx = width / 2 if args.cx is None else args.cx
    cy = height / 2 if args.cy is None else args.cy
    return Camera(width, height, args.fx, args.fy, cx, cy, kind="orthographic" if args.orthographic else "perspective")


def _cmd_apply(args) -> int:
    """AO of a user's own depth map file, or of every frame of a dataset (--out-dir)."""
    if args.out_dir is not None:
        return _apply_dataset(args)
    if args.out is None:
        raise UsageError("apply needs --out FILE (one depth map) or --out-dir FOLDER (files, folders, globs, stacks)")
    if len(args.depth_file) != 1:
        raise UsageError(f"--out names one output file, but {len(args.depth_file)} inputs are given; use --out-dir")
    for flag, value in (("--devices", args.devices), ("--dask", args.dask), ("--strict", args.strict)):
        if value:
            raise UsageError(f"{flag} goes with --out-dir (a dataset job)")
    depth_file = args.depth_file[0]
    from .depth import linearize_depth, range_to_depth
    from .io import WRITE_FORMATS, read_depth, write_image
    _check_output_file(args.out, tuple(WRITE_FORMATS), "--out")
    _check_not_the_input(args.out, depth_file)
    _check_depth_array(depth_file, args.channel)
    raw = read_depth(depth_file, channel=args.channel, scale=args.scale)
    if args.camera_json is not None:
        if any(getattr(args, k) is not None for k in ("fov", "fx", "fy", "cx", "cy")) or args.orthographic:
            raise UsageError("give the camera either with flags (--fov, --fx, ...) or with --camera-json, not both")
        from .jobs import CameraSpec

        camera = CameraSpec.from_json(args.camera_json).camera(raw.shape)
    else:
        camera = _camera_from_args(args, raw.shape)
    _check_device(args, (camera.width, camera.height))
    if args.depth_kind == "linear":
        depth = raw
    elif args.depth_kind == "range":
        depth = range_to_depth(raw, camera)
    else:
        if args.near is None or args.far is None:
            raise UsageError(f"--depth-kind {args.depth_kind} needs --near and --far")
        depth = linearize_depth(raw, args.near, args.far, args.depth_kind)
    ao = registry.method(args.method).run(depth, camera, None, radius=args.radius, samples=args.samples, device=args.device)
    write_image(args.out, ao)
    print(f"{args.out}: {args.method} of {depth_file} ({camera.width}x{camera.height}), "
          f"radius {_num(args.radius)}")
    return 0


def _check_not_the_input(out: str, depth_file: str) -> None:
    """Refuse an output that is the input file itself (by any path or link): it would be overwritten."""
    try:
        same = os.path.exists(out) and os.path.samefile(out, depth_file)
    except OSError:
        same = False
    if same:
        raise UsageError(f"--out {out} is the input file {depth_file}: writing AO there would destroy the depth "
                         f"map; name another output file")


def _apply_dataset(args) -> int:
    """apply --out-dir: every frame of the inputs, resumable, on --devices or a Dask cluster (ibao_cl.dataset)."""
    from .jobs import CameraSpec, Conversion, FileJob

    if args.out is not None:
        raise UsageError("give --out (one output file) or --out-dir (a folder for a dataset's outputs), not both")
    flags = {k: getattr(args, k) for k in ("fov", "fx", "fy", "cx", "cy")}
    camera = None
    if any(v is not None for v in flags.values()) or args.orthographic:
        camera = CameraSpec(**flags, orthographic=args.orthographic)
    job = FileJob.plan(args.depth_file, args.out_dir, method=args.method,
                       params={"radius": args.radius, "samples": args.samples}, camera=camera,
                       camera_json=args.camera_json,
                       conversion=Conversion(args.depth_kind, args.near, args.far, args.channel, args.scale))
    names = _name_list(args.devices) if args.devices else None
    progress = Progress("apply", unit="frame")
    if args.dask:
        if names is not None and len(names) > 1:
            raise UsageError("with --dask each worker runs one device: name it with --device (or set "
                             "$IBAO_CL_DEVICE on the workers)")
        from . import dask as ibao_dask

        client, cluster = ibao_dask.cluster_client(args.dask)
        try:
            summary = ibao_dask.run_file_job(job, client, device=names[0] if names else args.device,
                                             strict=args.strict, progress=progress)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        from .dataset import resolve_devices

        runtimes = resolve_devices(names if names else args.device)  # NoDeviceError now, before any frame
        summary = job.run(runtimes, strict=args.strict, progress=progress)
    for line in summary.lines():
        print(line)
    if summary.failed:
        name, reason = summary.failed[0]
        more = f" (and {len(summary.failed) - 1} more, listed above)" if len(summary.failed) > 1 else ""
        stopped = "; --strict stopped the run there" if summary.stopped else ""
        print(f"error: {name}: {reason}{more}{stopped}", file=sys.stderr)
        return 2
    return 0


def _check_depth_array(path: str, channel) -> None:
    """A .npy of more than one channel needs --channel: depth is (H, W), and the file names no channel."""
    if channel is not None or os.path.splitext(path)[1].lower() != ".npy" or not os.path.isfile(path):
        return
    try:
        shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
    except Exception:  # read_depth reports an unreadable file
        return
    if len(shape) == 3 and shape[2] != 1:
        # More channels than an image file holds (RGBA), and few rows: a (K, H, W) stack of frames.
        if shape[2] > MAX_IMAGE_CHANNELS and shape[0] <= MAX_IMAGE_CHANNELS:
            raise UsageError(f"{path!r} holds an array of shape {shape}; depth must be (H, W) -- a stack of "
                             f"{shape[0]} depth maps of {shape[1]}x{shape[2]}? save one .npy per frame (apply "
                             f"--out-dir maps a folder of them), or pass --channel N to read it as (H, W, C)")
        raise UsageError(f"{path!r} holds an array of shape {shape}; depth must be (H, W) -- "
                         f"pass --channel N to take one of its {shape[2]} channels")


def _cmd_compare(args) -> int:
    """Contact sheet and quality table of every method against the ray-traced reference."""
    _check_output_file(args.out, (".png",), "--out (the contact sheet)")
    if args.json:
        _check_folder_writable(os.path.dirname(args.json) or ".", args.json)
    methods = _name_list(args.methods, "--methods")
    if not methods:
        raise UsageError("--methods names no method")
    for name in methods:
        registry.method(name)  # unknown names fail now, not after the reference
    if args.time_repeats < 0:
        raise UsageError(f"--time-repeats must be 0 (no timing) or more, got {args.time_repeats}")
    width, height = args.size
    _check_memory(f"compare at {width}x{height} with {args.rays} rays",
                  _image_bytes(_banded(args.size, args.guard_band), args.rays,
                               images=len(methods) * len(args.samples) + 1))
    _check_device(args, _banded(args.size, args.guard_band))
    from .quality import contact_sheet, evaluate, figures_table, pareto_chart

    scene = _scene(args)
    progress = Progress("reference AO", unit="px")
    evaluation = evaluate(scene, size=args.size, methods=methods, samples=args.samples, rays=args.rays,
                          device=args.device, progress=progress.callback, time_repeats=args.time_repeats,
                          guard_band=args.guard_band)
    progress.close()
    sheets = _sheet_paths(args.out, args.samples)
    for n, path in sheets.items():
        contact_sheet(evaluation, path, samples=n,
                      title=f"{scene.name}, {width}x{height}, {_radius_text(args, scene)}, {n} samples")
    chart = None
    if args.time_repeats:
        chart = f"{os.path.splitext(args.out)[0]}-pareto.png"
        pareto_chart(evaluation.figures, chart, title=f"{scene.name}, {width}x{height}, R = {_num(scene.radius)}, "
                                                      f"on {_device_label(args.device)}")
    print(figures_table(evaluation.figures))
    if args.json:
        _write_json(args.json, {"scene": scene.name, "size": list(args.size), "radius": scene.radius,
                                "rays": args.rays, "figures": evaluation.figures})
    print(f"contact sheet{'s' if len(sheets) > 1 else ''}: {', '.join(sheets.values())}"
          + (f", quality against time: {chart}" if chart else "") + (f", figures: {args.json}" if args.json else ""))
    return 0


def _sheet_paths(out: str, samples) -> dict:
    """``{samples: path}`` of compare's contact sheets: ``out`` for 16 samples (or the first count), and
    ``<out>-<N>samples.png`` for every other count."""
    first = 16 if 16 in samples else samples[0]
    stem = os.path.splitext(out)[0]
    return {int(n): out if n == first else f"{stem}-{int(n)}samples.png" for n in dict.fromkeys(samples)}


def _device_label(device) -> str:
    from .runtime import get_runtime

    return get_runtime(device).info.label


def _cmd_profile(args) -> int:
    """Cache-model report per method and depth bin, and measured times along the fly-through."""
    from .profiler import preset as lookup_preset

    methods = _profile_methods(args.methods)
    _check_profile_size(args, methods, args.path_frames)  # at most that many frames
    lookup_preset(args.preset)
    scene = _scene(args)
    poses = _path_poses(scene.path, args.path_frames)
    rt = _check_device(args, args.size)
    with _output_folder(args.out):
        reports, paths = _profile_runs(args, scene, methods, poses)
        _print_profile_table(reports, paths)
        _write_profile(args, scene, rt.info.label, reports, paths)
    print(f"wrote {os.path.join(args.out, 'profile.json')} and PNG plots")
    return 0


def _profile_methods(text: str) -> list[str]:
    kernels = _name_list(text, "--methods")
    if not kernels:
        raise UsageError(f"--methods names no kernel; choose from {', '.join(KERNELS)}")
    for name in kernels:
        registry.kernel(name)  # an InputError that lists the choices
    return kernels


def _path_poses(path: list, frames: int) -> list:
    """``frames`` poses spread evenly over the path, its first and last included (all if it is shorter)."""
    if frames == 0:
        return []
    if frames >= len(path):
        return list(path)
    return [path[i] for i in np.linspace(0, len(path) - 1, frames).round().astype(int)]


def _check_profile_size(args, methods: list, frames: int) -> None:
    from .memory import GBUFFER_BYTES_PER_PIXEL, gbuffer_bytes
    from .profiler.profile import profile_bytes

    width, height = args.size
    traced = max(profile_bytes(m, width, height, samples=args.samples) for m in methods)
    needed = max(gbuffer_bytes(width, height), width * height * GBUFFER_BYTES_PER_PIXEL + traced)
    path_width, path_height = args.path_size
    if frames:
        path_traced = max(profile_bytes(m, path_width, path_height, samples=args.samples) for m in methods)
        needed = max(needed, gbuffer_bytes(path_width, path_height) * frames + path_traced)
    _check_memory(f"profile at {width}x{height} with {args.samples} samples", needed)


def _profile_runs(args, scene, methods: list, poses: list):
    from .gbuffer import render_gbuffer
    from .profiler import profile, profile_path

    camera = scene.camera(*args.size)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    reports, paths = {}, {}
    progress = started(len(methods) * (1 + len(poses)), "profile")
    for name in methods:
        prof = profile(name, gb.depth, camera, normals=gb.normals, preset=args.preset, samples=args.samples,
                       radius=scene.radius, device=args.device)
        reports[name] = prof.report
        progress.update(1)
        if poses:
            paths[name] = profile_path(name, scene, poses, size=args.path_size, preset=args.preset,
                                       samples=args.samples, repeats=args.repeats, device=args.device,
                                       progress=lambda done, total: progress.update(1))
    progress.close()
    return reports, paths


def _write_profile(args, scene, device_label: str, reports: dict, paths: dict) -> None:
    from .profiler.plots import plot_depth_bins, plot_path, plot_reuse

    _write_json(os.path.join(args.out, "profile.json"), {
        "scene": scene.name, "size": list(args.size), "samples": args.samples, "radius": scene.radius,
        "device": device_label, "reports": reports, "paths": {k: v.as_dict() for k, v in paths.items()},
    })
    title = f"{scene.name} {args.size[0]}x{args.size[1]}, {args.samples} samples, preset {args.preset}"
    plot_depth_bins(reports, os.path.join(args.out, "depth_bins.png"), title=title)
    plot_reuse(reports, os.path.join(args.out, "reuse.png"), title=title)
    if paths:
        plot_path(paths, os.path.join(args.out, "path.png"),
                  title=f"{scene.name} path at {args.path_size[0]}x{args.path_size[1]}: {device_label} "
                        f"(time) and {args.preset} (misses)")


def _print_profile_table(reports: dict, paths: dict) -> None:
    def fmt(value, spec):
        return "-" if value is None else format(value, spec)

    for name, report in reports.items():
        o = report["overall"]
        print(f"\n{name} on {report['preset']['name']} ({report['preset']['part']}): "
              f"{fmt(o['fetches_per_pixel'], '.1f')} fetches/px, L1 hit {fmt(o['l1_hit_rate'], '.3f')}, "
              f"L2 hit {fmt(o['l2_hit_rate'], '.3f')}, DRAM {fmt(o['dram_bytes_per_pixel'], '.1f')} B/px, "
              f"{fmt(o['lines_per_request'], '.1f')} lines/request")
        print("  depth range       pixels  footprint  L1 hit  L2 hit  DRAM B/px  lines/req")
        for b in report["by_depth"]:
            print(f"  {b['depth_lo']:7.2f}-{b['depth_hi']:<7.2f} {b['pixels']:8d} {fmt(b['footprint_texels'], '10.0f')} "
                  f"{fmt(b['l1_hit_rate'], '7.3f')} {fmt(b['l2_hit_rate'], '7.3f')} "
                  f"{fmt(b['dram_bytes_per_pixel'], '10.1f')} {fmt(b['lines_per_request'], '10.1f')}")
        if name in paths:
            s = paths[name].swing
            print(f"  path swing: time max/min {fmt(s['kernel_ms']['max_over_min'], '.2f')}, max/median "
                  f"{fmt(s['kernel_ms']['max_over_median'], '.2f')}; L1 misses max/min "
                  f"{fmt(s['l1_misses']['max_over_min'], '.2f')}")


def _cmd_bench(args) -> int:
    """Fig. 5 (time against samples), the path swings and quality, on this machine's device."""
    from . import bench

    suite = _bench_suite(args, bench)
    scene = suite.scene if not isinstance(suite.scene, str) else None
    if scene is None:
        from .scenes import builtin

        scene = builtin(suite.scene)
    path_frames = -(-len(scene.path) // suite.path_stride)
    _check_bench_size(suite, path_frames)
    _check_device(args, suite.size)
    with _output_folder(args.out):
        progress = started(bench.steps(suite, path_frames, args.profile), "bench")
        report = bench.run_suite(suite, device=args.device, profile=args.profile, progress=progress.update)
        progress.close()
        json_path, png_path = os.path.join(args.out, "bench.json"), os.path.join(args.out, "bench.png")
        bench.write_json(report, json_path)
        bench.write_png(report, png_path)
    print(bench.table(report))
    print(f"\nwrote {json_path} and {png_path} ({report['seconds']:.0f} s)")
    return 0


def _bench_suite(args, bench):
    """The suite of --quick (or the full one) with the command line's overrides."""
    suite = bench.QUICK if args.quick else bench.FIG5
    methods = tuple(_name_list(args.methods, "--methods")) if args.methods else None
    if methods is not None:
        unknown = [m for m in methods if m not in METHODS]
        if unknown or not methods:
            raise UsageError(f"--methods: unknown {', '.join(unknown) or '(none given)'}; "
                             f"choose from {', '.join(METHODS)}")
    custom = args.scene != suite.scene or args.eye is not None or args.up is not None or args.radius is not None
    suite = suite.with_overrides(size=args.size, samples=tuple(args.samples) if args.samples else None,
                                 methods=methods, repeats=args.repeats, guard_band=args.guard_band or None)
    _check_bench_size(suite, path_frames=0)  # at once, before a scene is built
    return suite.with_overrides(scene=_scene(args)) if custom else suite


def _check_bench_size(suite, path_frames: int) -> None:
    """The sweep's G-buffer, every path frame resident on the device, and the quality reference."""
    from .memory import gbuffer_bytes

    width, height = suite.size
    needed = gbuffer_bytes(width, height) + path_frames * width * height * FRAME_BYTES_PER_PIXEL
    needed = max(needed, _image_bytes(suite.quality_size, suite.quality_rays, images=len(suite.samples) * 3))
    _check_memory(f"bench at {width}x{height}", needed)


# ---- the parser -------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m ibao_cl", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("devices", help="list the OpenCL devices")
    p.set_defaults(run=_cmd_devices)

    p = sub.add_parser("render", help="AO of a scene view to an image file")
    _add_scene_options(p, size="1280x720", up=True)
    p.add_argument("--method", default="ibao", choices=[*METHODS, "reference"],
                   help=f"{', '.join(METHODS)} (ssao = SSAO + bilateral; ssao-raw = its noisy pass) or reference "
                        "(ray traced)")
    p.add_argument("--samples", type=_count, default=16, help="samples per pixel (default 16)")
    p.add_argument("--rays", type=_count, default=256, help="rays per pixel of the reference (default 256)")
    p.add_argument("--out", default=None, help="output image: .png (8-bit) or .exr (float32), ...")
    p.add_argument("--depth-out", default=None,
                   help="also write the linear view depth (+inf: no surface) here: .exr, .tif, .pfm or .npy; "
                        "'apply' takes it with the --fov render prints")
    _add_guard_option(p, "--out and --depth-out are")
    _add_device_option(p)
    p.set_defaults(run=_cmd_render)

    p = sub.add_parser("apply", help="AO of your own depth map file, or of a whole dataset (--out-dir)")
    p.add_argument("depth_file", nargs="+", metavar="INPUT",
                   help="EXR/TIFF/PFM/HDR float image, 16-bit PNG (with --scale) or .npy; with --out-dir also "
                        "folders, globs ('frames/*.exr') and (T, H, W) .npy/.npz stacks")
    p.add_argument("--fov", type=_fov, default=None, help="vertical field of view in degrees")
    p.add_argument("--fx", type=_positive, default=None, help="focal length x in pixels (or pixels per unit)")
    p.add_argument("--fy", type=_positive, default=None, help="focal length y in pixels (or pixels per unit)")
    p.add_argument("--cx", type=float, default=None, help="principal point x in pixels (default: centre)")
    p.add_argument("--cy", type=float, default=None, help="principal point y in pixels (default: centre)")
    p.add_argument("--orthographic", action="store_true", help="fx, fy are pixels per world unit")
    p.add_argument("--depth-kind", default="linear", choices=["linear", "range", "gl", "d3d", "reversed"],
                   help="what the file stores (default: linear view depth)")
    p.add_argument("--near", type=float, default=None, help="near plane (gl, d3d, reversed)")
    p.add_argument("--far", type=float, default=None, help="far plane (gl, d3d, reversed; inf allowed for reversed)")
    p.add_argument("--channel", default=None,
                   help="channel of a multi-channel image or (H, W, C) .npy (default: Z/depth/first; .npy: needed)")
    p.add_argument("--scale", type=_positive, default=None, help="world units per integer step (integer images)")
    p.add_argument("--method", default="ibao", choices=list(METHODS), help="AO method (default ibao)")
    p.add_argument("--radius", type=_positive, default=1.0, help="AO radius in world units (default 1)")
    p.add_argument("--samples", type=_count, default=16, help="samples per pixel (default 16)")
    p.add_argument("--out", default=None, help="output image: .exr (float32) or .png")
    p.add_argument("--out-dir", default=None,
                   help="folder for a dataset's AO files, named as the inputs (a stack's frames: STACK/000000.npy); "
                        "resumable: a rerun skips the outputs that are complete")
    p.add_argument("--camera-json", default=None,
                   help='camera of every sequence as JSON ({"fov": 60} or {"fx": .., "fy": .., "cx": .., "cy": ..}); '
                        "without it or the flags above, each sequence's sidecar: STACK.json or FOLDER/camera.json")
    p.add_argument("--devices", default=None,
                   help="comma-separated OpenCL device names to spread the frames over (--out-dir), e.g. pocl,NVIDIA")
    p.add_argument("--strict", action="store_true", help="stop at the first bad frame (default: report, skip it)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help='run the frames on a Dask cluster: tcp://scheduler:8786, or local:N for N local workers '
                        '(pip install "ibao_cl[dask]")')
    _add_device_option(p)
    p.set_defaults(run=_cmd_apply)

    p = sub.add_parser("compare", help="contact sheet and quality table against the ray-traced reference")
    _add_scene_options(p, size="640x360", up=True)
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated (default: {','.join(METHODS)})")
    p.add_argument("--samples", type=_int_list, default=[16], help="sample counts, e.g. 8,16,32 (default 16)")
    p.add_argument("--rays", type=_count, default=256, help="rays per pixel of the reference (default 256)")
    p.add_argument("--out", default="compare.png",
                   help="contact sheet of 16 samples (or the first count), a .png (default compare.png); other "
                        "counts go to <out>-<N>samples.png")
    p.add_argument("--json", default=None, help="also write the figures as JSON here")
    p.add_argument("--time-repeats", type=int, default=5,
                   help="device-time runs per point for the quality-against-time chart <out>-pareto.png "
                        "(median; default 5, 0 for no timing)")
    _add_guard_option(p, "the figures and the sheet are of")
    _add_device_option(p)
    p.set_defaults(run=_cmd_compare)

    p = sub.add_parser("profile", help="GPU cache-model reports per depth bin and swings along the path")
    _add_scene_options(p, size="640x360", up=True)
    main_kernels = ",".join(dict.fromkeys(m.main for m in METHODS.values() if not m.reference))
    p.add_argument("--methods", default=main_kernels,
                   help=f"comma-separated kernels, of {', '.join(KERNELS)} (default: each method's main kernel, "
                        f"{main_kernels})")
    p.add_argument("--preset", default="hd3870", help="cache preset: hd3870, ga102, h100, rdna2, host-cpu, ...")
    p.add_argument("--samples", type=_count, default=16, help="samples per pixel (default 16)")
    p.add_argument("--path-frames", type=_count_or_zero, default=8,
                   help="frames of the fly-through to profile, spread evenly over it (default 8; 0: none)")
    p.add_argument("--path-size", type=_size, default=_size("320x180"), help="WxH along the path (default 320x180)")
    p.add_argument("--repeats", type=_count, default=5, help="timed runs per path frame (default 5)")
    p.add_argument("--out", required=True,
                   help="output folder for profile.json and the PNG plots (removed again on failure if this made it)")
    _add_device_option(p)
    p.set_defaults(run=_cmd_profile)

    p = sub.add_parser("bench", help="the paper's Fig. 5 and swing experiment on this machine's OpenCL device")
    p.add_argument("--quick", action="store_true", help=f"320x180, few repeats: {QUICK_BENCH_TIME}")
    p.add_argument("--scene", default="nave", help="built-in scene or mesh file (with --eye/--target)")
    p.add_argument("--eye", type=_vector, default=None, help="camera position x,y,z (mesh files)")
    p.add_argument("--target", type=_vector, default=None, help="point looked at x,y,z (mesh files)")
    p.add_argument("--up", type=_vector, default=None, help="the world's up x,y,z (default 0,1,0; 0,0,1 for z-up meshes)")
    p.add_argument("--radius", type=_positive, default=None, help="AO radius in world units (default: the scene's)")
    p.add_argument("--size", type=_size, default=None, help="WxH (default 1280x720; 320x180 with --quick)")
    p.add_argument("--samples", type=_int_list, default=None,
                   help="sample counts (default 4,8,16,32,64; 4,8,16,32 with --quick)")
    p.add_argument("--methods", default=None,
                   help=f"comma-separated, of {', '.join(METHODS)} (default: all but the reference "
                        f"{', '.join(n for n, m in METHODS.items() if m.reference)})")
    p.add_argument("--repeats", type=_count, default=None, help="timed rounds (default 10; 5 with --quick)")
    p.add_argument("--profile", action="store_true",
                   help="also simulate the path's cache misses and every point's memory traffic, all passes "
                        "summed, for a chart of quality against traffic (HD 3870 model; minutes at 1280x720)")
    p.add_argument("--out", default="bench-out",
                   help="folder for bench.json and bench.png (default bench-out; removed on failure if this made it)")
    _add_guard_option(p, "its quality figures are of")
    _add_device_option(p)
    p.set_defaults(run=_cmd_bench)
    return parser


#: What ``bench --quick`` takes, measured (--help says it).
QUICK_BENCH_TIME = "about 25 s on a 2-core CPU the first time (kernel builds, its reference), 10 s after"


# ---- running a command: one line and an exit status for every failure ---------------------------

def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - every failure ends in one line and a status
        code, message = _classify(exc)
        if os.environ.get("IBAO_CL_TRACEBACK"):
            import traceback

            traceback.print_exc()
        print(f"error: {message}", file=sys.stderr)
        return code


def _classify(exc: Exception) -> tuple[int, str]:
    """Exit status and one-line message: 2 for the user's errors, 1 for ours."""
    if isinstance(exc, (InputError, NoDeviceError, OSError)):
        return 2, _one_line(exc)
    if isinstance(exc, ValueError) and not isinstance(exc, DeviceError):
        # Modules not yet on ibao_cl.errors (camera, io, scenes) raise it for a bad file or camera;
        # a plain TypeError cannot come from the command line's parsed options: a bug.
        return 2, _one_line(exc)
    if isinstance(exc, MemoryError) or type(exc).__name__ == "MemoryError":  # numpy's and pyopencl's
        return 2, f"out of memory ({_one_line(exc)}); try a smaller --size"
    first_line = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, KernelBuildError):
        from .runtime import build_hint

        hint = build_hint(str(exc))
        if hint:  # the device's compiler builds nothing: the installation's problem, not ours
            return 2, f"{first_line.rstrip(':')}: {hint}"
    return 1, (f"internal error, please report it with IBAO_CL_TRACEBACK=1 set: {type(exc).__name__}: "
               f"{first_line}")


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
