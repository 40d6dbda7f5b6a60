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

The file-level job the command line (``apply --out-dir``) and Dask workers
run on this engine -- inputs from globs, folders and stacks, resumable
outputs -- is :class:`ibao_cl.jobs.FileJob`.
"""

from __future__ import annotations

import collections
import functools
import os
import queue
import threading
import time
import weakref
import zipfile
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from . import _checks
from .camera import Camera
from .errors import InputError, InputTypeError
from .frame import upload_frame
from .runtime import Runtime, get_runtime

__all__ = ["map_frames", "resolve_devices", "COMPLETE_LOG"]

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
    spec: object = None  #: the file job's FrameSpec (ibao_cl.jobs), when there is one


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
