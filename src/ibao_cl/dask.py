"""AO of frame stacks and file jobs on Dask: ``pip install "ibao_cl[dask]"`` (dask[array], distributed).

- :func:`map_frames` (and :func:`ibao`, :func:`ssao`, :func:`hbao`,
  :func:`gtao`, :func:`vbao`): a lazy ``dask.array`` of AO frames from a
  ``(T, H, W)`` stack, through ``map_blocks`` -- a block holds whole frames
  (the stack is rechunked to full ``H, W``; its chunking along T is kept, and
  a NumPy stack becomes one frame per chunk), and a block of several frames
  runs pipelined on its worker's device (:func:`ibao_cl.map_frames`).
  Composable with the rest of the user's graph; computed wherever the graph
  is (threads, processes, a distributed cluster).
- :func:`run_file_job`: ``apply --out-dir ... --dask ADDRESS`` -- the frames
  of a :class:`ibao_cl.jobs.FileJob` that are not complete, in tasks of a
  few consecutive frames on a distributed cluster (``tcp://host:8786``, or
  ``local:N`` for a ``LocalCluster`` of N worker processes).  Workers read
  the inputs and write the outputs themselves (the paths must be the same on
  every worker: a shared file system); the client records the outputs they
  report as complete, so resuming works as for a local run.

Each worker builds its :class:`~ibao_cl.runtime.Runtime` once (kept on the
worker, for every task it runs); the device is the worker's default
(``$IBAO_CL_DEVICE`` on the worker) or the one named by ``device=``.
Dask is imported when one of these functions runs, not when this module is.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np

from . import dataset, jobs
from .errors import InputError, InputTypeError

EXTRA_HINT = 'pip install "ibao_cl[dask]"  (dask[array] and distributed)'
#: Frames per task of a file job on a cluster (consecutive frames pipeline on the worker's device).
FRAMES_PER_TASK = 4

__all__ = ["map_frames", "ibao", "ssao", "hbao", "gtao", "vbao", "ssrt", "run_file_job", "cluster_client", "EXTRA_HINT"]


def _require(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"ibao_cl.dask needs {module.split('.')[0]} ({exc}): {EXTRA_HINT}") from exc


# ---- one runtime per worker ---------------------------------------------------------------------

_WORKER_RUNTIMES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def worker_runtime(device=None):
    """This worker's Runtime for ``device`` (built on its first task, then reused); the process's outside a worker."""
    from .runtime import Runtime, get_runtime

    worker = _current_worker()
    if worker is None:
        return get_runtime(device)
    with _LOCK:
        runtimes = _WORKER_RUNTIMES.setdefault(worker, {})
        if device not in runtimes:
            runtimes[device] = Runtime(device)
        return runtimes[device]


def runtimes_built(dask_worker=None) -> int:
    """How many runtimes this worker has built (``client.run(runtimes_built)`` asks every worker)."""
    worker = dask_worker if dask_worker is not None else _current_worker()
    return len(_WORKER_RUNTIMES.get(worker, {})) if worker is not None else 0


def _current_worker():
    try:
        from distributed import get_worker
    except ImportError:
        return None
    try:
        return get_worker()
    except ValueError:  # not in a worker's task
        return None


# ---- dask.array ---------------------------------------------------------------------------------

def map_frames(stack, camera, *, method: str = "ibao", device: str | None = None, **params):
    """A lazy ``(T, H, W)`` float32 dask array of the AO of every frame of ``stack``.

    ``stack`` is a dask array or anything ``dask.array.from_array`` takes (a
    NumPy array or memmap: one frame per chunk).  Every frame is bit for bit
    :func:`ibao_cl.map_frames`'s (and the public function's) result.
    ``device`` is a device name for the workers (a Runtime does not travel).
    Method and keyword names are checked now, values when a frame runs.
    """
    da = _require("dask.array")
    from .camera import Camera

    dataset._plan(method, params)  # unknown methods and keywords, at once
    if not isinstance(camera, Camera):
        raise InputTypeError(f"camera must be an ibao_cl.Camera, got {type(camera).__name__}")
    if device is not None and not isinstance(device, str):
        raise InputTypeError(f"device must be a device name (str) that every worker resolves, got "
                             f"{type(device).__name__}")
    if not isinstance(stack, da.Array):
        if getattr(stack, "ndim", None) != 3:
            raise InputError(f"stack must be a (T, H, W) array, got shape {getattr(stack, 'shape', None)}")
        stack = da.from_array(stack, chunks=(1, -1, -1))
    if stack.ndim != 3:
        raise InputError(f"stack must be a (T, H, W) array, got shape {stack.shape}")
    if tuple(stack.shape[1:]) != camera.shape:
        raise InputError(f"camera is {camera.width}x{camera.height} (width x height) but the stack's frames have "
                         f"shape {tuple(stack.shape[1:])} (height, width); they must match")
    stack = stack.rechunk({1: -1, 2: -1})
    name = f"ibao_cl-{method}-" + _tokenize(stack, camera, method, device, params)
    return stack.map_blocks(_block, camera=camera, method=method, device=device, params=params, dtype=np.float32,
                            meta=np.empty((0, 0, 0), np.float32), name=name)


def _tokenize(*args) -> str:
    from dask.base import tokenize

    return tokenize(*args)


def _block(block: np.ndarray, *, camera, method: str, device, params: dict) -> np.ndarray:
    """The AO of a block of whole frames, on this worker's runtime."""
    out = np.empty(block.shape, np.float32)
    if block.shape[0] == 0:
        return out
    rt = worker_runtime(device)
    for t, ao in enumerate(dataset.map_frames(np.asarray(block), camera, method=method, devices=[rt], **params)):
        out[t] = ao
    return out


def _method_function(method: str):
    def function(stack, camera, *, device: str | None = None, **params):
        return map_frames(stack, camera, method=method, device=device, **params)

    function.__name__ = function.__qualname__ = method
    function.__doc__ = (f"A lazy dask array of ``{method}`` AO of every frame of ``stack`` "
                        f"(:func:`map_frames` with ``method={method!r}``).")
    return function


ibao = _method_function("ibao")
ssao = _method_function("ssao")
hbao = _method_function("hbao")
gtao = _method_function("gtao")
vbao = _method_function("vbao")
ssrt = _method_function("ssrt")


# ---- the file job on a cluster ------------------------------------------------------------------

def cluster_client(address: str):
    """A ``distributed.Client`` for ``tcp://host:port`` (a running scheduler) or ``local:N`` (a new LocalCluster).

    Returns ``(client, cluster)``; ``cluster`` is the LocalCluster this made
    (None for a scheduler address).  Close both when done.
    """
    distributed = _require("distributed")
    if not isinstance(address, str) or not address:
        raise InputError(f"--dask takes tcp://host:port or local:N, got {address!r}")
    if address.startswith("local"):
        _, _, count = address.partition(":")
        try:
            workers = int(count) if count else 2
        except ValueError:
            workers = 0
        if workers < 1:
            raise InputError(f"--dask local:N takes a number of workers N >= 1, got {address!r}")
        # ":0": the scheduler's HTTP server on a free port, never a clash with another cluster's 8787
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=":0")
        return distributed.Client(cluster), cluster
    if "://" not in address:
        address = f"tcp://{address}"
    try:
        client = distributed.Client(address, timeout="10s")
    except OSError as exc:
        raise InputError(f"no Dask scheduler answers at {address!r}: {exc}") from None
    return client, None


def _task(job: jobs.FileJob, frames: list, device) -> list:
    """A worker's share: compute and write ``frames``; their records (the client logs them)."""
    rt = worker_runtime(device)
    return list(job.compute(frames, [rt]))


def run_file_job(job: jobs.FileJob, client, *, device: str | None = None, strict: bool = False,
                 progress: jobs.Progress | None = None, frames_per_task: int = FRAMES_PER_TASK
                 ) -> jobs.JobSummary:
    """Compute ``job``'s frames that are not complete on the cluster of ``client``; the summary.

    ``client`` is a ``distributed.Client`` (or an address for
    :func:`cluster_client`, closed again at the end).  Tasks of
    ``frames_per_task`` consecutive frames; each record is logged as its task
    returns; with ``strict`` the first failure cancels what is left.
    """
    distributed = _require("distributed")
    owned = None
    if isinstance(client, str):
        client, cluster = cluster_client(client)
        owned = (client, cluster)
    try:
        todo, done = job.pending()
        books = jobs.Bookkeeper(job, len(job.frames), len(done), strict, progress)
        books.summary.devices = [f"{len(client.scheduler_info().get('workers', {}))} Dask workers"]
        if todo:
            import os

            os.makedirs(job.out_dir, exist_ok=True)
        books.start(len(todo))
        size = max(1, int(frames_per_task))
        futures = [client.submit(_task, job, todo[i:i + size], device, pure=False) for i in range(0, len(todo), size)]
        stop = False
        try:
            for future in distributed.as_completed(futures):
                for record in future.result():  # a task's fatal error (device, package) is raised here
                    if books.add(record):
                        stop = True
                        break
                if stop:
                    break
        finally:
            if stop or any(not f.done() for f in futures):
                client.cancel(futures)
        return books.finish()
    finally:
        if owned is not None:
            owned[0].close()
            if owned[1] is not None:
                owned[1].close()
