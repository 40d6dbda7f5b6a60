"""Whole datasets: AO of frame sequences, pipelined on one device or spread over several.

:func:`map_frames` is the library call: frames in (arrays, a ``(T, H, W)``
stack or memmap, paths), AO frames out, in order.  Each device gets one
worker thread with its own queue (a :class:`~ibao_cl.runtime.Runtime` keeps
queues and buffers per thread) and two frame slots: while the device runs
frame *k*'s passes, its thread loads, checks and enqueues frame *k + 1* into
the other slot, and frame *k − 1*'s result is handed over by a non-blocking
download with its event.  The queue is in order, so the device runs its
commands back to back; what overlaps is the host's part of every frame
(reading a file, decoding, the range check, enqueueing, writing) with the
device's kernels.  Several devices pull frames from one shared source as they
free up and a reorder buffer gives the results back in input order.  Every
frame's result is bit for bit what ``ibao_cl.methods.method(name).run`` gives.

:class:`FileJob` is the file-level job the command line (``apply --out-dir``)
and Dask workers (:mod:`ibao_cl.dask`) run: inputs from globs, folders and
``.npy``/``.npz`` stacks; output names that mirror the inputs; a camera per
sequence; per-frame failures reported and skipped; and resumability -- every
write is atomic (:func:`ibao_cl.io.atomic_write`) and every finished output
is recorded in ``<out-dir>/.ibao_cl-complete.jsonl`` with the job it belongs
to (method, parameters, camera, input file and its stat) and the output's own
size and mtime, so that a rerun skips exactly the outputs that are complete
for the same job and redoes the rest.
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
import queue
import re
import sys
import threading
import time
import weakref
import zipfile
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from . import _checks
from .camera import Camera
from .errors import DeviceError, InputError, InputTypeError
from .frame import upload_frame
from .runtime import Runtime, get_runtime

__all__ = ["map_frames", "CameraSpec", "Conversion", "FileJob", "FrameRecord", "JobSummary", "Progress",
           "resolve_devices", "COMPLETE_LOG"]

#: Frame slots per device: the frame the device runs and the one its thread prepares.
SLOTS = 2
#: Results a device may run ahead of the consumer (per device), beyond its slots.
AHEAD = 4
#: The record of finished outputs inside an output folder (one JSON object a line).
COMPLETE_LOG = ".ibao_cl-complete.jsonl"
#: Input extensions of single frames (``ibao_cl.io.READ_FORMATS``) and of stacks.
FRAME_EXTENSIONS = (".exr", ".tif", ".tiff", ".pfm", ".hdr", ".png", ".npy")
STACK_EXTENSIONS = (".npy", ".npz")
#: Output extension of an input extension that cannot be written (HDR) and of stack frames.
OUTPUT_EXTENSION = {".hdr": ".exr"}
STACK_FRAME_EXTENSION = ".npy"
#: A 3-D ``.npy`` whose last axis is at most this long is an (H, W, C) image, not a (T, H, W) stack.
MAX_IMAGE_CHANNELS = 4


def check_no_links(out_dir: str, path: str) -> None:
    """Raise :class:`InputError` if ``path``, or a folder of it below ``out_dir``, is a symbolic link.

    Nothing is written outside the output folder: a link inside it would lead
    a write (or the log's append) to wherever it points.
    """
    current = out_dir
    for part in os.path.relpath(path, out_dir).split(os.sep):
        current = os.path.join(current, part)
        if os.path.islink(current):
            raise InputError(f"{current!r} is a symbolic link inside the output folder {out_dir!r}; outputs are "
                             f"never written through links: remove it, or choose another --out-dir")


# =========================================================================== planning one method


@dataclass(frozen=True)
class _Plan:
    """A registered method and the keywords its pipeline (and public function) take."""

    method: object  #: ibao_cl.methods.Method
    params: object  #: its checked parameters

    @property
    def name(self) -> str:
        return self.method.name


def _plan(method: str, params: dict) -> _Plan:
    """The method to run and its checked parameters (the method's own checks).

    ``blur`` is accepted as the public functions take it: ``blur=False`` on a
    filtered method (``ssao``) runs its raw pass (``ssao-raw``).  Values are
    checked here, by the method's own checks, before any frame is read.
    """
    from . import methods as registry

    m = registry.method(method)
    keywords = dict(params)
    for name in ("device", "devices"):
        if name in keywords:
            raise InputTypeError(f"map_frames takes devices= (names or Runtimes), not {name}= among the method's "
                                 f"parameters")
    if "normals" in keywords:
        raise InputTypeError("map_frames reconstructs normals from each frame's depth; normals= is not taken")
    if "blur" in keywords:
        blur = _checks.boolean("blur", keywords.pop("blur"))
        fixed = m.fixed.get("blur")
        if fixed is not None and blur != fixed:
            raise InputError(f"method {m.name!r} fixes blur={fixed}; use "
                             f"{m.name.removesuffix('-raw')!r} for the filtered method")
        if fixed is None and not blur:
            raw = f"{m.name}-raw"
            if raw not in registry.METHODS:
                raise InputError(f"method {m.name!r} has no unfiltered variant (blur=False)")
            m = registry.method(raw)
    return _Plan(m, m.params(keywords))


def resolve_devices(devices=None) -> list[Runtime]:
    """The runtimes of ``devices``: None (the default device), a name, a Runtime, a pyopencl.Device, or a list."""
    if devices is None or isinstance(devices, (str, Runtime)) or type(devices).__name__ == "Device":
        devices = [devices]
    try:
        listed = list(devices)
    except TypeError:
        raise InputTypeError(f"devices must be a device name, a Runtime or a list of them, got "
                             f"{type(devices).__name__}") from None
    if not listed:
        raise InputError("devices= names no device")
    return [get_runtime(d) for d in listed]


# =========================================================================== frame sources


@dataclass
class _Item:
    """One frame to compute: its position, a name for messages and how to load it."""

    index: int
    name: str
    load: Callable[[], tuple[np.ndarray, Camera]]
    spec: object = None  #: the FileJob's FrameSpec, when there is one


def _stack_items(stack: np.ndarray, camera: Camera, label: str = "frame") -> Iterator[_Item]:
    for t in range(stack.shape[0]):
        yield _Item(t, f"{label} {t}", functools.partial(_stack_frame, stack, t, camera))


def _stack_frame(stack, t: int, camera: Camera):
    return np.asarray(stack[t]), camera


def _path_frame(path, camera: Camera):
    from .io import read_depth

    return read_depth(path), camera


def _array_frame(array, camera: Camera):
    return array, camera


def _frame_items(frames, camera: Camera) -> Iterator[_Item]:
    """Items of ``frames``: a ``(T, H, W)`` array or memmap, a ``.npy``/``.npz`` stack's path, or an iterable."""
    if isinstance(frames, (str, os.PathLike)):
        path = os.fspath(frames)
        if os.path.splitext(path)[1].lower() not in STACK_EXTENSIONS:
            raise InputTypeError(f"frames {path!r}: a single path must be a .npy or .npz stack; pass a list of "
                                 f"paths for image files")
        return _stack_items(_open_stack(path)[0], camera, label=os.path.basename(path))
    if isinstance(frames, np.ndarray):
        if frames.ndim == 2:
            raise InputError(f"frames is one (H, W) depth map of shape {frames.shape}; pass [depth] or a "
                             f"(T, H, W) stack")
        if frames.ndim != 3:
            raise InputError(f"frames must be a (T, H, W) stack, got an array of shape {frames.shape}")
        return _stack_items(frames, camera)
    try:
        iterator = iter(frames)
    except TypeError:
        raise InputTypeError(f"frames must be a (T, H, W) array, a list of paths or an iterable of (H, W) arrays, "
                             f"got {type(frames).__name__}") from None

    def items():
        for i, frame in enumerate(iterator):
            if isinstance(frame, (str, os.PathLike)):
                yield _Item(i, os.fspath(frame), functools.partial(_path_frame, frame, camera))
            else:
                yield _Item(i, f"frame {i}", functools.partial(_array_frame, frame, camera))
    return items()


#: Open stacks (memmaps; a .npz's array, loaded whole), the most recently used first out of the last few.
_STACKS: collections.OrderedDict = collections.OrderedDict()
_STACKS_LOCK = threading.Lock()
STACKS_KEPT = 4


def _open_stack(path: str, key: str | None = None) -> tuple[np.ndarray, str]:
    """A ``.npy`` stack memory-mapped, or a ``.npz`` stack's array (loaded once), and its key; cached."""
    try:
        info = os.stat(path)
    except OSError as exc:
        raise InputError(f"stack {path!r} could not be read: {exc.strerror or exc}") from None
    cache_key = (os.path.abspath(path), key, info.st_size, info.st_mtime_ns)
    with _STACKS_LOCK:
        if cache_key not in _STACKS:
            _STACKS[cache_key] = _load_stack(path, key)
            while len(_STACKS) > STACKS_KEPT:
                _STACKS.popitem(last=False)
        _STACKS.move_to_end(cache_key)
        return _STACKS[cache_key]


def _load_stack(path: str, key: str | None) -> tuple[np.ndarray, str]:
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".npy":
            data, key = np.load(path, mmap_mode="r", allow_pickle=False), ""
        else:
            with np.load(path, allow_pickle=False) as archive:
                key = _npz_key(path, list(archive.files), key)
                data = archive[key]
    except InputError:
        raise
    except Exception as exc:  # zip and format errors of a damaged file
        raise InputError(f"stack {path!r} could not be read: {exc}") from None
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3 or data.dtype.kind not in "fiu" or data.dtype == bool:
        raise InputError(f"stack {path!r} holds {data.dtype} data of shape {data.shape}; expected (T, H, W) depth")
    return data, key


def _npz_key(path: str, keys: list, key: str | None) -> str:
    if key is not None:
        if key not in keys:
            raise InputError(f"stack {path!r} has no array {key!r}; it holds {', '.join(keys)}")
        return key
    if "depth" in keys:
        return "depth"
    if len(keys) == 1:
        return keys[0]
    raise InputError(f"stack {path!r} holds {len(keys)} arrays ({', '.join(keys)}) and none is called 'depth'")


def _stack_length(path: str, key: str | None = None) -> int:
    """Frames in a stack, from its header only (``.npz``: the member's ``.npy`` header)."""
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".npy":
            shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
        else:
            with zipfile.ZipFile(path) as archive:
                members = [n.removesuffix(".npy") for n in archive.namelist()]
                key = _npz_key(path, members, key)
                with archive.open(f"{key}.npy") as member:
                    version = np.lib.format.read_magic(member)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape = read_header(member)[0]
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"stack {path!r} could not be read: {exc}") from None
    if len(shape) == 2:
        return 1
    if len(shape) != 3:
        raise InputError(f"stack {path!r} holds an array of shape {tuple(shape)}; expected (T, H, W)")
    return int(shape[0])


# =========================================================================== the pipelined engine


@dataclass
class _Result:
    index: int
    item: _Item
    ao: np.ndarray | None = None
    error: BaseException | None = None
    device: str = ""  #: the label of the device that ran it
    worker: int = -1  #: which of the run's devices (its position in ``devices``)
    events: dict = field(default_factory=dict)  #: profiling events, when the engine traces


@dataclass
class _InFlight:
    """A frame enqueued in one slot: its download's event and host array (or its error)."""

    item: _Item
    ao: np.ndarray | None = None
    done: object = None  #: the download's event
    error: BaseException | None = None
    keep: tuple = ()  #: what must outlive the commands (the frame's buffers, the host depth)
    events: dict = field(default_factory=dict)  #: "normals", "passes", "download" (profiling)


def _upload(depth, camera: Camera, rt: Runtime, tag: str):
    """:func:`ibao_cl.frame.upload_frame` with the depth copy on the upload queue: ``(frame, the copy's event)``.

    On a GPU the copy overlaps the previous frame's kernels; the frame's
    normals pass waits for it.  The slot's buffers are free: the frame that
    used them last has been downloaded (:meth:`_Worker._loop`).  The event is
    kept with the frame (``frame.transfers``), so that dropping it never waits.
    """
    frame = upload_frame(depth, camera, device=rt, tag=tag, copy_queue=rt.copy_queue("upload"))
    return frame, frame.transfers[0]


def _enqueue_download(rt: Runtime, buffer, shape, wait_for):
    """The frame's AO copied back on the download queue once ``wait_for`` (its last pass) is done: ``(array, event)``.

    On a GPU it overlaps the next frame's kernels (:func:`_upload`).
    """
    rt.queue.flush()  # the passes must be on their way before another queue waits for them
    downloads = rt.copy_queue("download")
    out, event = rt.enqueue_download_image(buffer, shape, wait_for=wait_for, queue=downloads)
    downloads.flush()
    return out, event


class _Engine:
    """Frames of one source through one or more devices; results in order (:meth:`results`)."""

    def __init__(self, items: Iterable[_Item], plan: _Plan, runtimes: list[Runtime], *, trace: list | None = None):
        self.source = iter(items)
        self.plan = plan
        self.runtimes = runtimes
        self.window = len(runtimes) * (SLOTS + AHEAD)
        self.cond = threading.Condition()
        self.source_lock = threading.Lock()
        self.ready: dict[int, _Result] = {}
        self.taken = 0  # items pulled from the source
        self.exhausted = False
        self.source_error: BaseException | None = None
        self.fatal: BaseException | None = None
        self.stopped = False
        self.trace = trace  # (time, device, what, index) of every submit and finish, when a list
        self.workers = [_Worker(self, rt, i) for i, rt in enumerate(runtimes)]

    # -- called by workers --------------------------------------------------------------
    def take(self, block: bool):
        """The next item; ``None`` when the source is done (or the run stopped); ``False`` if no room and not ``block``.

        The source is read under its own lock, not the engine's, so that a
        slow source (a generator that renders) holds up no delivery.
        """
        with self.cond:
            while not self.stopped and len(self.ready) >= self.window:
                if not block:
                    return False
                self.cond.wait()
            if self.stopped or self.exhausted:
                return None
        with self.source_lock:
            if self.stopped or self.exhausted:
                return None
            try:
                item = next(self.source)
            except StopIteration:
                with self.cond:
                    self.exhausted = True
                    self.cond.notify_all()
                return None
            except BaseException as exc:  # noqa: BLE001 - a failing source ends the run at its position
                with self.cond:
                    self.source_error, self.exhausted = exc, True
                    self.cond.notify_all()
                return None
            with self.cond:
                item.index = self.taken
                self.taken += 1
            return item

    def deliver(self, result: _Result) -> None:
        with self.cond:
            self.ready[result.index] = result
            self.cond.notify_all()

    def fail(self, exc: BaseException) -> None:
        with self.cond:
            if self.fatal is None:
                self.fatal = exc
            self.cond.notify_all()

    def note(self, device: int, what: str, index: int) -> None:
        if self.trace is not None:
            self.trace.append((time.perf_counter(), device, what, index))

    # -- called by the consumer ----------------------------------------------------------
    def results(self) -> Iterator[_Result]:
        self.handles = [_POOL.start(worker.rt, worker.run) for worker in self.workers]
        try:
            position = 0
            while True:
                with self.cond:
                    while (position not in self.ready and self.fatal is None
                           and not (self.exhausted and position >= self.taken)):
                        self.cond.wait()
                    if self.fatal is not None:
                        raise self.fatal
                    if position not in self.ready:
                        if self.source_error is not None:
                            raise self.source_error
                        return
                    result = self.ready.pop(position)
                    self.cond.notify_all()
                yield result
                position += 1
        finally:
            self.stop()

    def stop(self) -> None:
        with self.cond:
            self.stopped = True
            self.cond.notify_all()
        for handle in getattr(self, "handles", ()):
            handle.wait()


class _PooledThread(threading.Thread):
    """A device thread that outlives one run: its per-thread queue, kernels and buffers serve the next run too."""

    def __init__(self, pool: _ThreadPool, rt: Runtime):
        super().__init__(name=f"ibao_cl-dataset-{pool.started}", daemon=True)
        self.pool, self.runtime_ref = pool, weakref.ref(rt)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()

    def run(self) -> None:
        while True:
            job = self.inbox.get()
            if job is None:
                return
            function, done = job
            try:
                function()
            finally:
                del function, job
                if not self.pool.release(self):
                    done.set()
                    return
                done.set()


class _ThreadPool:
    """Idle device threads per Runtime (daemon threads: an abandoned run never holds up the interpreter's exit).

    A run takes an idle thread of its runtime or starts one, and gives it
    back when its job returns; at most :data:`IDLE_THREADS` wait per runtime,
    and they end when the runtime is collected.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.idle: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self.started = 0
        self.busy = 0

    def start(self, rt: Runtime, function: Callable[[], None]) -> threading.Event:
        """Run ``function`` on a device thread of ``rt``; the event is set when it has returned."""
        with self.lock:
            idle = self.idle.get(rt)
            if idle is None:
                idle = self.idle[rt] = []
                weakref.finalize(rt, _end_threads, idle)
            thread = idle.pop() if idle else None
            if thread is None:
                self.started += 1
                thread = _PooledThread(self, rt)
                thread.start()
            self.busy += 1
        done = threading.Event()
        thread.inbox.put((function, done))
        return done

    def release(self, thread: _PooledThread) -> bool:
        """Back to the idle list; False if the thread is to end (too many idle, or its runtime is gone)."""
        with self.lock:
            self.busy -= 1
            rt = thread.runtime_ref()
            idle = self.idle.get(rt) if rt is not None else None
            if idle is None or len(idle) >= IDLE_THREADS:
                return False
            idle.append(thread)
            return True


def _end_threads(idle: list) -> None:
    for thread in list(idle):
        thread.inbox.put(None)
    idle.clear()


#: Idle device threads kept per Runtime (one per device a run uses; more for concurrent runs).
IDLE_THREADS = 4
_POOL = _ThreadPool()


class _Worker:
    """One device's part of a run (on a pooled device thread): keeps two frames in flight."""

    def __init__(self, engine: _Engine, rt: Runtime, number: int):
        self.engine, self.rt, self.number = engine, rt, number

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self.engine.fail(exc)

    def _loop(self) -> None:
        engine, pending, count = self.engine, collections.deque(), 0
        while True:
            if len(pending) < SLOTS:
                item = engine.take(block=not pending)
                if item is None and not pending:
                    return
                if item:
                    pending.append(self._submit(item, count))
                    count += 1
                    continue
                if item is False:  # the consumer is behind by a whole window: hand over the oldest first
                    engine.note(self.number, "full", -1)
            if pending:
                self._finish(pending.popleft())

    def _submit(self, item: _Item, count: int) -> _InFlight:
        engine, rt, plan = self.engine, self.rt, self.engine.plan
        engine.note(self.number, "submit", item.index)
        try:
            depth, camera = item.load()
        except Exception as exc:  # noqa: BLE001 - this frame's error, in its place
            return _InFlight(item, error=exc)
        try:
            tag = f"dataset:{count % SLOTS}"
            frame, copied = _upload(depth, camera, rt, tag)
            out = rt.buffer(f"{tag}:out", frame.shape.padded_pixels * 4)
            passes = plan.method.enqueue(frame, plan.params, out)
            ao, done = _enqueue_download(rt, out, frame.shape, passes[-1:])
            events = {"upload": copied, "normals": frame.events, "passes": passes, "download": done} \
                if engine.trace is not None else {}
            return _InFlight(item, ao=ao, done=done, keep=(frame, out, depth, copied), events=events)
        except Exception as exc:  # noqa: BLE001 - this frame's error, in its place
            return _InFlight(item, error=exc)

    def _finish(self, flight: _InFlight) -> None:
        engine = self.engine
        result = _Result(flight.item.index, flight.item, device=self.rt.info.label, worker=self.number)
        if flight.error is not None:
            result.error = flight.error
        else:
            try:
                if flight.done is not None:
                    flight.done.wait()
                result.ao = flight.ao
            except Exception as exc:  # noqa: BLE001
                result.error = exc
        if flight.events:
            result.events = flight.events
        engine.note(self.number, "finish", flight.item.index)
        engine.deliver(result)


def _located(exc: BaseException, item: _Item) -> BaseException:
    """``exc`` with the frame it belongs to named in front of its message (same type where it can be made)."""
    message = f"{item.name}: {exc}"
    try:
        located = type(exc)(message)
    except Exception:  # noqa: BLE001 - exception types with other constructors keep theirs
        if hasattr(exc, "add_note"):
            exc.add_note(f"in {item.name}")
        return exc
    located.__cause__ = exc
    return located


# =========================================================================== the library call


def map_frames(frames, camera: Camera, *, method: str = "ibao", devices=None, **params) -> Iterator[np.ndarray]:
    """AO of every frame of a sequence, in order, pipelined on one or more devices.

    Parameters
    ----------
    frames : (T, H, W) array or memmap, iterable of (H, W) arrays or paths, or a stack's path
        The depth maps (linear view depth, as the methods take them).  A
        memmap's frames are read by the device threads as they go; paths are
        read with :func:`ibao_cl.io.read_depth` (``.npy``/``.npz`` stack path:
        its frames).  An iterable is consumed lazily, a frame at a time.
    camera : Camera
        Intrinsics of every frame (a frame of another size raises).
    method : str
        A registered method (``ibao_cl.methods.METHODS``): ``ibao``, ``ssao``,
        ``ssao-raw``, ``hbao``, ...
    devices : name, Runtime, pyopencl.Device, or a list of them, optional
        Where to run; several devices share the frames (each takes the next
        one as it frees up) and the results still come back in input order.
        Default: the default device (``$IBAO_CL_DEVICE``, a GPU, else PoCL).
    **params
        The method's keywords, as its public function takes them
        (``radius=``, ``samples=``, ``blur_radius=``, ...).

    Yields
    ------
    (H, W) float32 ndarray
        Each frame's AO, bit for bit what ``method(name).run(depth, camera,
        **params)`` returns.

    Raises
    ------
    InputError, InputTypeError
        An unknown method or keyword (at the call), a bad value (at the first
        frame), or a bad frame (when the iteration reaches it, with the frame
        named in the message; the frames before it are yielded first).
    """
    plan = _plan(method, params)
    if not isinstance(camera, Camera):
        raise InputTypeError(f"camera must be an ibao_cl.Camera, got {type(camera).__name__}")
    runtimes = resolve_devices(devices)
    items = _frame_items(frames, camera)
    return _map(items, plan, runtimes)


def _map(items, plan: _Plan, runtimes: list[Runtime]) -> Iterator[np.ndarray]:
    for result in _Engine(items, plan, runtimes).results():
        if result.error is not None:
            raise _located(result.error, result.item) from result.error
        yield result.ao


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


class Progress:
    """Frames done, frames/s and ETA: a tqdm bar on a terminal, elsewhere a line on stderr every tenth."""

    def __init__(self, desc: str = "apply", stream=None):
        self.desc, self.stream = desc, stream if stream is not None else sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.total = self.done = self.failed = 0
        self.logged, self.started, self.bar = -1, time.perf_counter(), None

    def start(self, total: int) -> None:
        self.total, self.started = total, time.perf_counter()
        if self.tty and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit="frame", file=self.stream, leave=False, smoothing=0.1)

    def update(self, count: int = 1, *, failed: bool = False) -> None:
        self.done += count
        self.failed += int(failed)
        if self.bar is not None:
            self.bar.update(count)
            if self.failed:
                self.bar.set_postfix(failed=self.failed, refresh=False)
            return
        if self.total:
            tenth = min(10, 10 * self.done // self.total)
            if tenth > self.logged:
                self.logged = tenth
                elapsed = time.perf_counter() - self.started
                rate = self.done / elapsed if elapsed > 0 else 0.0
                eta = (self.total - self.done) / rate if rate > 0 else float("nan")
                print(f"{self.desc}: {self.done}/{self.total} frames ({100 * self.done // self.total} %), "
                      f"{rate:.2f} frames/s, ETA {eta:.0f} s" + (f", {self.failed} failed" if self.failed else ""),
                      file=self.stream, flush=True)

    def message(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(f"{self.desc}: {text}", file=self.stream)
        else:
            print(f"{self.desc}: {text}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
