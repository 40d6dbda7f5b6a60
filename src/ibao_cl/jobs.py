"""File jobs: a dataset of files in, AO files out, resumable -- what ``apply --out-dir`` and Dask workers run.

:class:`FileJob` takes inputs from globs, folders and ``.npy``/``.npz``
stacks; output names mirror the inputs; a camera per sequence
(:class:`CameraSpec`); per-frame failures are reported and skipped; and it is
resumable -- every write is atomic (:func:`ibao_cl.io.atomic_write`) and
every finished output is recorded in ``<out-dir>/.ibao_cl-complete.jsonl``
with the job it belongs to (method, parameters, camera, input file and its
stat) and the output's own size and mtime (:class:`Bookkeeper`), so that a
rerun skips exactly the outputs that are complete for the same job and
redoes the rest.  The frames run through :mod:`ibao_cl.dataset`'s
multi-device engine; :class:`ibao_cl.progress.Progress` reports them.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import glob
import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from .camera import Camera
from .dataset import (COMPLETE_LOG, FRAME_EXTENSIONS, MAX_IMAGE_CHANNELS, OUTPUT_EXTENSION, STACK_EXTENSIONS,
                      STACK_FRAME_EXTENSION, _Engine, _Item, _open_stack, _plan, _stack_length, check_no_links,
                      resolve_devices)
from .errors import DeviceError, InputError
from .progress import Progress
from .runtime import Runtime

__all__ = ["CameraSpec", "Conversion", "FileJob", "FrameRecord", "JobSummary", "Progress", "Bookkeeper"]


# =========================================================================== cameras and stored depth


@dataclass(frozen=True)
class CameraSpec:
    """A sequence's camera as the command line or a JSON sidecar gives it; the frame size comes from each frame.

    ``fov`` (vertical, degrees) or ``fx`` and ``fy`` (pixels, or pixels per
    world unit with ``orthographic``), optional ``cx``, ``cy`` (default: the
    image centre), and optionally the ``width`` and ``height`` every frame
    must have.
    """

    fov: float | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    orthographic: bool = False
    width: int | None = None
    height: int | None = None
    source: str = "the command line"

    FIELDS = ("fov", "fx", "fy", "cx", "cy", "orthographic", "width", "height")

    def check(self) -> CameraSpec:
        """Raise :class:`InputError` if this cannot make a camera; returns self."""
        if self.fov is not None:
            if any(v is not None for v in (self.fx, self.fy, self.cx, self.cy)):
                raise InputError(f"camera from {self.source}: give either fov or fx/fy/cx/cy, not both")
            if self.orthographic:
                raise InputError(f"camera from {self.source}: an orthographic camera takes fx, fy, not fov")
        elif self.fx is None or self.fy is None:
            raise InputError(f"camera from {self.source}: the camera needs --fov F, or --fx and --fy (with optional "
                             f"--cx --cy), or a JSON sidecar with them")
        self.camera((self.height or 64, self.width or 64))  # intrinsics in range
        return self

    def camera(self, shape) -> Camera:
        height, width = (int(v) for v in shape[:2])
        if (self.width is not None and self.width != width) or (self.height is not None and self.height != height):
            raise InputError(f"frame is {width}x{height} but the camera from {self.source} is "
                             f"{self.width}x{self.height}")
        if self.fov is not None:
            return Camera.from_fov(width, height, self.fov)
        cx = width / 2 if self.cx is None else self.cx
        cy = height / 2 if self.cy is None else self.cy
        kind = "orthographic" if self.orthographic else "perspective"
        return Camera(width, height, self.fx, self.fy, cx, cy, kind=kind)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.FIELDS}

    @classmethod
    def from_json(cls, path: str) -> CameraSpec:
        """A camera sidecar: ``{"fov": 60}`` or ``{"fx": ..., "fy": ..., "cx": ..., "cy": ..., "orthographic": false}``.

        ``fov_y_deg`` is taken for ``fov``; ``width``/``height`` optional;
        other keys are refused (a typo must not pass silently).
        """
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
        except OSError as exc:
            raise InputError(f"camera JSON {path!r} could not be read: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise InputError(f"camera JSON {path!r} is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise InputError(f"camera JSON {path!r} must hold an object like {{\"fov\": 60}}")
        data = dict(data)
        if "fov_y_deg" in data:
            data.setdefault("fov", data.pop("fov_y_deg"))
        if data.get("kind") in ("orthographic", "perspective"):
            data.setdefault("orthographic", data.pop("kind") == "orthographic")
        unknown = sorted(set(data) - set(cls.FIELDS))
        if unknown:
            raise InputError(f"camera JSON {path!r}: unknown keys {unknown}; expected {', '.join(cls.FIELDS)}")
        values = {}
        for key, value in data.items():
            if key == "orthographic":
                if not isinstance(value, bool):
                    raise InputError(f"camera JSON {path!r}: orthographic must be true or false, got {value!r}")
            elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                        or not math.isfinite(value)):
                raise InputError(f"camera JSON {path!r}: {key} must be a finite number, got {value!r}")
            values[key] = value
        for key in ("width", "height"):
            if values.get(key) is not None:
                if int(values[key]) != values[key] or values[key] < 1:
                    raise InputError(f"camera JSON {path!r}: {key} must be a positive integer, got {values[key]!r}")
                values[key] = int(values[key])
        return cls(**values, source=f"camera JSON {path!r}").check()


@dataclass(frozen=True)
class Conversion:
    """How a file's stored values become linear depth: the channel, the integer scale and the depth kind."""

    depth_kind: str = "linear"  #: linear, range, gl, d3d or reversed
    near: float | None = None
    far: float | None = None
    channel: str | None = None
    scale: float | None = None
    stack_key: str | None = None  #: the array of a .npz stack (default "depth", or its only one)

    def check(self) -> Conversion:
        if self.depth_kind not in ("linear", "range", "gl", "d3d", "reversed"):
            raise InputError(f"depth kind must be linear, range, gl, d3d or reversed, got {self.depth_kind!r}")
        if self.depth_kind in ("gl", "d3d", "reversed"):
            if self.near is None or self.far is None:
                raise InputError(f"--depth-kind {self.depth_kind} needs --near and --far")
            from .depth import linearize_depth

            linearize_depth(np.full((1, 1), 0.5, np.float32), self.near, self.far, self.depth_kind)
        return self

    def read(self, path: str) -> np.ndarray:
        from .io import read_depth

        channel = self.channel
        if channel is not None and isinstance(channel, str) and channel.isdigit():
            channel = int(channel)
        return read_depth(path, channel=channel, scale=self.scale)

    def stack_frame(self, frame: np.ndarray) -> np.ndarray:
        """A stack's frame as float32, integer stacks scaled by ``scale`` (needed for them)."""
        frame = np.asarray(frame)
        if frame.dtype.kind in "iu":
            if self.scale is None:
                raise InputError(f"the stack holds integer data ({frame.dtype}); pass --scale (world units per "
                                 f"integer step)")
            return (frame.astype(np.float64) * self.scale).astype(np.float32)
        return frame if self.scale is None else (frame.astype(np.float64) * self.scale).astype(np.float32)

    def convert(self, raw: np.ndarray, camera: Camera) -> np.ndarray:
        from .depth import linearize_depth, range_to_depth

        if self.depth_kind == "linear":
            return raw
        if self.depth_kind == "range":
            return range_to_depth(raw, camera)
        return linearize_depth(raw, self.near, self.far, self.depth_kind)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


# =========================================================================== the file job


@dataclass(frozen=True)
class Sequence:
    """Frames that share a camera: a stack, or the image files of one folder."""

    name: str  #: for messages (relative to the inputs' common folder)
    camera: CameraSpec
    orthographic: bool = False


@dataclass(frozen=True)
class FrameSpec:
    """One frame of a :class:`FileJob`: where it comes from, where its AO goes, and its job key."""

    name: str  #: shown in messages: "shots/0001.exr", "seq.npy[12]"
    source: str  #: absolute path of the image file or stack
    index: int | None  #: frame of a stack (None: an image file)
    output: str  #: absolute path of the AO file
    sequence: int
    key: str = ""  #: the job identity the completion record must carry
    error: str | None = None  #: a failure found while listing (an unreadable stack)


@dataclass(frozen=True)
class FrameRecord:
    """What became of one frame: written (with the output's stat), skipped as complete, or failed with a reason."""

    name: str
    output: str
    status: str  #: "written", "complete", "failed"
    reason: str = ""
    key: str = ""
    size: int = 0
    mtime_ns: int = 0
    seconds: float = 0.0

    def log_line(self, out_dir: str) -> str:
        from . import __version__

        return json.dumps({"output": os.path.relpath(self.output, out_dir), "job": self.key, "size": self.size,
                           "mtime_ns": self.mtime_ns, "version": __version__}, separators=(",", ":"))


@dataclass
class JobSummary:
    """The end of a run: counts, failures with their reasons, throughput."""

    total: int = 0
    written: int = 0
    complete: int = 0
    failed: list = field(default_factory=list)  #: (name, reason)
    seconds: float = 0.0
    devices: list = field(default_factory=list)
    stopped: bool = False  #: --strict ended the run at its first failure

    @property
    def frames_per_s(self) -> float:
        return self.written / self.seconds if self.seconds > 0 else 0.0

    def lines(self) -> list[str]:
        head = (f"{self.total} frame{'s' if self.total != 1 else ''}: {self.written} written, "
                f"{self.complete} already complete (skipped), {len(self.failed)} failed")
        if self.stopped:
            head += ", stopped at the first failure (--strict)"
        lines = [head]
        if self.written:
            lines.append(f"throughput: {self.written} frames in {self.seconds:.1f} s, {self.frames_per_s:.2f} frames/s"
                         + (f" on {', '.join(dict.fromkeys(self.devices))}" if self.devices else ""))
        for name, reason in self.failed:
            lines.append(f"failed: {name}: {reason}")
        return lines


def _natural(text: str):
    """Sort key that puts frame_2 before frame_10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", text)]


def _is_glob(text: str) -> bool:
    return any(c in text for c in "*?[") and not os.path.exists(text)


def expand_inputs(inputs: Iterable[str]) -> list[str]:
    """Files named by ``inputs``: literal files, folders (their frame and stack files) and globs, deduplicated."""
    found, seen = [], set()
    for text in inputs:
        text = os.fspath(text)
        if _is_glob(text):
            matches = sorted((p for p in glob.glob(text, recursive=True) if os.path.isfile(p)), key=_natural)
            if not matches:
                raise InputError(f"no file matches {text!r}")
        elif os.path.isdir(text):
            matches = sorted((os.path.join(text, n) for n in os.listdir(text)
                              if not n.startswith(".") and os.path.splitext(n)[1].lower() in
                              FRAME_EXTENSIONS + STACK_EXTENSIONS and os.path.isfile(os.path.join(text, n))),
                             key=_natural)
            if not matches:
                raise InputError(f"the folder {text!r} holds no depth files ({', '.join(FRAME_EXTENSIONS)}, .npz)")
        elif os.path.isfile(text):
            matches = [text]
        else:
            raise InputError(f"depth file {text!r} does not exist")
        for path in matches:
            real = os.path.realpath(path)
            if real not in seen:
                seen.add(real)
                found.append(os.path.abspath(path))
    return found


def _is_stack(path: str, channel) -> bool:
    """A ``.npz``, or a ``(T, H, W)`` ``.npy``: 3-D, its last axis longer than an image's channels, no ``--channel``."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npz":
        return True
    if ext != ".npy" or channel is not None:
        return False
    try:
        shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
    except Exception:  # noqa: BLE001 - read_depth reports an unreadable file as that frame's failure
        return False
    return len(shape) == 3 and shape[2] > MAX_IMAGE_CHANNELS


def _stat_key(path: str) -> tuple:
    try:
        info = os.stat(path)
        return info.st_size, info.st_mtime_ns
    except OSError:
        return None, None


@dataclass
class FileJob:
    """Depth files in, AO files out, resumable: what ``apply --out-dir`` runs locally or on Dask workers.

    Build one with :meth:`plan`; :meth:`pending` lists the frames whose
    output is not complete, :meth:`run` computes them here and
    :func:`ibao_cl.dask.run_file_job` on a cluster.  Picklable: a worker
    receives the job and the frames it is to compute.
    """

    out_dir: str
    method: str
    params: dict
    conversion: Conversion
    sequences: list
    frames: list

    # -- building ------------------------------------------------------------------------
    @classmethod
    def plan(cls, inputs: Iterable[str], out_dir: str, *, method: str = "ibao", params: dict | None = None,
             camera: CameraSpec | None = None, camera_json: str | None = None,
             conversion: Conversion | None = None) -> FileJob:
        """List the frames of ``inputs`` and name their outputs under ``out_dir``.

        ``camera`` (flags) or ``camera_json`` (a file) give every sequence its
        camera; without either, each sequence needs a sidecar: ``<stack>.json``
        beside a stack, ``camera.json`` in a folder of frames.
        """
        params = dict(params or {})
        _plan(method, params)  # unknown methods and keywords fail now
        conversion = (conversion or Conversion()).check()
        if camera is not None and camera_json is not None:
            raise InputError("give the camera either with flags (--fov, --fx, ...) or with --camera-json, not both")
        shared = camera.check() if camera is not None else (
            CameraSpec.from_json(camera_json) if camera_json is not None else None)
        out_dir = os.path.abspath(out_dir)
        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise InputError(f"--out-dir {out_dir!r} exists and is not a folder")
        files = expand_inputs(inputs)
        root = os.path.commonpath([os.path.dirname(p) for p in files])
        sequences, seq_index, frames = [], {}, []

        def sequence_of(key: str, name: str, sidecar: str) -> int:
            if key not in seq_index:
                spec = shared
                if spec is None:
                    if not os.path.isfile(sidecar):
                        raise InputError(f"no camera for {name}: give --fov (or --fx/--fy), --camera-json, or a "
                                         f"sidecar {sidecar!r}")
                    spec = CameraSpec.from_json(sidecar)
                seq_index[key] = len(sequences)
                sequences.append(Sequence(name, spec, spec.orthographic))
            return seq_index[key]

        for path in files:
            rel = os.path.relpath(path, root)
            stem, ext = os.path.splitext(rel)
            if _is_stack(path, conversion.channel):
                seq = sequence_of(path, rel, os.path.splitext(path)[0] + ".json")
                try:
                    count, error = _stack_length(path, conversion.stack_key), None
                except InputError as exc:
                    count, error = 1, str(exc)
                for t in range(count):
                    output = os.path.join(out_dir, stem, f"{t:06d}{STACK_FRAME_EXTENSION}")
                    frames.append(FrameSpec(f"{rel}[{t}]" if error is None else rel, path,
                                            t if error is None else None, output, seq, error=error))
            else:
                folder = os.path.dirname(path)
                name = os.path.relpath(folder, root) if folder != root else (os.path.basename(root) or root)
                seq = sequence_of(folder, name, os.path.join(folder, "camera.json"))
                output = os.path.join(out_dir, stem + OUTPUT_EXTENSION.get(ext.lower(), ext))
                frames.append(FrameSpec(rel, path, None, output, seq))
        outputs = collections.Counter(f.output for f in frames)
        clash = [o for o, n in outputs.items() if n > 1]
        if clash:
            raise InputError(f"two inputs would write the same output {clash[0]!r}; give them separate --out-dir runs")
        sources = {os.path.realpath(p) for p in files}
        overwrite = [f for f in frames if os.path.realpath(f.output) in sources]
        if overwrite:
            raise InputError(f"the output of {overwrite[0].name} would overwrite the input {overwrite[0].source!r}; "
                             f"choose another --out-dir")
        job = cls(out_dir, method, params, conversion, sequences, [])
        job.frames = [dataclasses.replace(f, key=job._key(f)) for f in frames]
        return job

    def _key(self, frame: FrameSpec) -> str:
        """The identity a completion record must match: method, parameters, camera, conversion and the input.

        The input by its name relative to the inputs' common folder and its
        size and mtime, so that a tree moved as a whole stays complete, and a
        re-rendered input makes its output stale.
        """
        size, mtime = _stat_key(frame.source)
        identity = {
            "method": self.method, "params": {k: self.params[k] for k in sorted(self.params)},
            "camera": self.sequences[frame.sequence].camera.as_dict(), "conversion": self.conversion.as_dict(),
            "source": frame.name, "index": frame.index, "source_size": size, "source_mtime_ns": mtime,
        }
        return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:32]

    # -- resumability ----------------------------------------------------------------------
    @property
    def log_path(self) -> str:
        return os.path.join(self.out_dir, COMPLETE_LOG)

    def _records(self) -> dict:
        """The last record of every output in the log; lines that do not parse (a torn last line) are ignored."""
        records = {}
        try:
            with open(self.log_path, encoding="utf-8", errors="replace") as handle:
                for line in handle:
                    try:
                        entry = json.loads(line)
                        records[os.path.join(self.out_dir, entry["output"])] = entry
                    except (ValueError, KeyError, TypeError):
                        continue
        except FileNotFoundError:
            pass
        return records

    def is_complete(self, frame: FrameSpec, records: dict | None = None) -> bool:
        """Whether ``frame``'s output is complete: recorded for this job, and the file is the one recorded."""
        entry = (self._records() if records is None else records).get(frame.output)
        if entry is None or entry.get("job") != frame.key:
            return False
        return _stat_key(frame.output) == (entry.get("size"), entry.get("mtime_ns"))

    def pending(self) -> tuple[list[FrameSpec], list[FrameSpec]]:
        """``(to_compute, complete)``."""
        records = self._records()
        todo, done = [], []
        for frame in self.frames:
            (done if frame.error is None and self.is_complete(frame, records) else todo).append(frame)
        return todo, done

    def append_records(self, records: Iterable[FrameRecord]) -> None:
        """Add written outputs to the log (one line each, appended and flushed).

        A torn last line (a writer killed mid-line) is ended first, so that it
        stays one unreadable line and takes no new record with it.
        """
        lines = "".join(r.log_line(self.out_dir) + "\n" for r in records if r.status == "written")
        if lines:
            check_no_links(self.out_dir, self.log_path)
            with open(self.log_path, "a+b") as handle:
                handle.seek(0, os.SEEK_END)
                if handle.tell():
                    handle.seek(-1, os.SEEK_END)
                    if handle.read(1) != b"\n":
                        lines = "\n" + lines
                handle.write(lines.encode("utf-8"))
                handle.flush()

    # -- computing -------------------------------------------------------------------------
    def _items(self, frames: list[FrameSpec]) -> Iterator[_Item]:
        for i, frame in enumerate(frames):
            yield _Item(i, frame.name, functools.partial(self.load, frame), spec=frame)

    def load(self, frame: FrameSpec) -> tuple[np.ndarray, Camera]:
        """One frame's linear depth and camera."""
        if frame.error is not None:
            raise InputError(frame.error)
        spec = self.sequences[frame.sequence].camera
        if frame.index is None:
            raw = self.conversion.read(frame.source)
        else:
            stack, _ = _open_stack(frame.source, self.conversion.stack_key)
            raw = self.conversion.stack_frame(stack[frame.index])
        camera = spec.camera(raw.shape)
        return self.conversion.convert(raw, camera), camera

    def compute(self, frames: list[FrameSpec], runtimes: list[Runtime], *, trace=None) -> Iterator[FrameRecord]:
        """Compute and write ``frames`` on ``runtimes``; one record per frame, in order.

        A frame's failure (an unreadable file, a bad value, an unwritable
        output) is its record's reason; a failure of the device or the
        package (:class:`~ibao_cl.errors.DeviceError`, a bug) is raised.
        """
        from .io import write_image

        plan = _plan(self.method, self.params)
        started = time.perf_counter()
        for result in _Engine(self._items(frames), plan, runtimes, trace=trace).results():
            frame = result.item.spec
            error = result.error
            if error is None:
                try:
                    check_no_links(self.out_dir, frame.output)
                    os.makedirs(os.path.dirname(frame.output), exist_ok=True)
                    write_image(frame.output, result.ao)
                    size, mtime = _stat_key(frame.output)
                except Exception as exc:  # noqa: BLE001 - classified below
                    error = exc
            now = time.perf_counter()
            if error is None:
                yield FrameRecord(frame.name, frame.output, "written", key=frame.key, size=size, mtime_ns=mtime,
                                  seconds=now - started)
            elif _frame_failure(error):
                yield FrameRecord(frame.name, frame.output, "failed", reason=_reason(error), key=frame.key,
                                  seconds=now - started)
            else:
                raise error
            started = now

    def run(self, devices=None, *, strict: bool = False, progress: Progress | None = None) -> JobSummary:
        """Compute every frame whose output is not complete, here, on ``devices``; the summary."""
        runtimes = resolve_devices(devices)
        check_no_links(self.out_dir, self.log_path)
        todo, done = self.pending()
        books = Bookkeeper(self, len(self.frames), len(done), strict, progress)
        books.summary.devices = [rt.info.label for rt in runtimes]
        if todo:
            os.makedirs(self.out_dir, exist_ok=True)
        books.start(len(todo))
        records = self.compute(todo, runtimes)
        try:
            for record in records:
                if books.add(record):
                    break
        finally:
            records.close()
        return books.finish()


def _frame_failure(exc: BaseException) -> bool:
    """A failure of this frame's input or output (skipped), not of the device or the package (fatal)."""
    if isinstance(exc, DeviceError):
        return False
    return isinstance(exc, (InputError, OSError, ValueError))


def _reason(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class Bookkeeper:
    """Counts, log lines, progress and the --strict stop of one run, local or on Dask."""

    def __init__(self, job: FileJob, total: int, complete: int, strict: bool, progress: Progress | None):
        self.job, self.strict, self.progress = job, strict, progress
        self.summary = JobSummary(total=total, complete=complete)
        self.started = time.perf_counter()

    def start(self, todo: int) -> None:
        self.started = time.perf_counter()
        if self.progress is not None:
            self.progress.start(todo)

    def add(self, record: FrameRecord) -> bool:
        """Count one record (and log it); True if the run must stop (--strict and it failed)."""
        if record.status == "written":
            self.job.append_records([record])
            self.summary.written += 1
        elif record.status == "failed":
            self.summary.failed.append((record.name, record.reason))
            if self.progress is not None and not self.strict:
                self.progress.message(f"skipped {record.name}: {record.reason}")
        if self.progress is not None:
            self.progress.update(1, failed=record.status == "failed")
        if record.status == "failed" and self.strict:
            self.summary.stopped = True
            return True
        return False

    def finish(self) -> JobSummary:
        self.summary.seconds = time.perf_counter() - self.started
        if self.progress is not None:
            self.progress.close()
        return self.summary
