"""The OpenCL runtime: devices chosen by name, programs built once, buffers reused.

One long-lived :class:`Runtime` per device holds the context, the programs
built so far (one per source file and option set) and the constant tables
(sample kernels, patterns) -- all immutable once made, shared by every thread.
What a call mutates lives per thread: each thread that uses a Runtime gets
its own profiling queue, its own kernel objects (their argument state) and
its own pool of device buffers, so concurrent calls never see each other's
data and give the bits a single call gives.  The public functions use
:func:`get_runtime`'s shared one; code that calls in a loop can hold its own
and pass it as ``device=``.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.resources
import os
import re
import sys
import threading
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import InputTypeError, KernelBuildError, NoDeviceError, ResourceError

ENV_DEVICE = "IBAO_CL_DEVICE"
HEADER = "common.h"
#: Bytes per pixel of the widest per-pixel device buffer (IBAO's surfels: depth and area).
WIDEST_TEXEL_BYTES = 8
INSTALL_HINT = 'pip install "ibao_cl[pocl]"  (PoCL, a CPU OpenCL runtime as a wheel)'


@dataclass(frozen=True)
class LaunchShape:
    """How an image of ``width x height`` pixels maps onto NDRanges.

    Device images have ``pitch`` elements per row and ``rows`` rows: the size
    rounded up to whole work-groups of ``quantum`` pixels by ``group_rows``
    rows, so that every work-item stores all of its lanes.  A kernel that
    shades ``lanes`` adjacent pixels per work-item runs with work-groups of
    ``quantum / lanes`` x ``group_rows`` work-items.  ``lanes`` fixes one
    lane count for every kernel (traced runs, tests); None lets each kernel
    use the device's choice (:meth:`Runtime.kernel_lanes`).
    """

    width: int
    height: int
    quantum: int
    group_rows: int
    lanes: int | None = None

    @property
    def pitch(self) -> int:
        return -(-self.width // self.quantum) * self.quantum

    @property
    def rows(self) -> int:
        return -(-self.height // self.group_rows) * self.group_rows

    @property
    def padded_pixels(self) -> int:
        return self.pitch * self.rows

    def ndrange(self, lanes: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """``(global_size, local_size)`` of a kernel with ``lanes`` pixels per work-item."""
        if self.quantum % lanes:
            raise ValueError(f"{lanes} lanes do not divide the work-group width of {self.quantum} pixels")
        return (self.pitch // lanes, self.rows), (self.quantum // lanes, self.group_rows)


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as :func:`devices` lists it."""

    platform: str
    name: str
    type: str
    compute_units: int
    clock_mhz: int
    global_mem_bytes: int
    local_mem_bytes: int
    driver_version: str
    platform_version: str

    @property
    def label(self) -> str:
        return f"{self.platform} / {self.name}"

    @property
    def search_text(self) -> str:
        """What a ``device=`` name is matched against (PoCL's platform also answers to "pocl")."""
        alias = " (PoCL)" if "portable computing language" in self.platform.lower() else ""
        return f"{self.platform}{alias} / {self.name}".lower()


#: Intel's OpenCL CPU runtime as a wheel (``pip install "ibao_cl[intel]"``): its library lands in the
#: environment's ``lib/``, but the ICD file it ships names a build-time placeholder path, so the ICD loader
#: never finds it.  ``OCL_ICD_FILENAMES`` (ocl-icd, the loader pyopencl's wheels carry) loads a library in
#: addition to the vendors folder's.
INTEL_WHEEL_LIBRARY = "libintelocl.so"
INTEL_WHEEL_ICDS = ("intel-cpu.icd",)


def wheel_icd_libraries(prefix: str | None = None) -> list[str]:
    """OpenCL libraries installed as wheels under ``prefix`` (default ``sys.prefix``) that their own ICD
    files do not reach: today Intel's CPU runtime, when its ``intel-cpu.icd`` names a missing file."""
    prefix = sys.prefix if prefix is None else prefix
    library = os.path.join(prefix, "lib", INTEL_WHEEL_LIBRARY)
    if not os.path.isfile(library):
        return []
    for icd in INTEL_WHEEL_ICDS:
        try:
            with open(os.path.join(prefix, "etc", "OpenCL", "vendors", icd), encoding="utf-8") as f:
                named = f.readline().strip()
        except OSError:
            continue
        if named and os.path.isfile(named):
            return []  # its ICD file already works
    return [library]


def register_wheel_icds(environ=None) -> None:
    """Make the wheel-installed runtimes of :func:`wheel_icd_libraries` visible to the ICD loader.

    Sets ``OCL_ICD_FILENAMES`` unless the user set it; it takes effect if no
    OpenCL platform was listed yet in this process (the loader reads it once).
    """
    environ = os.environ if environ is None else environ
    if environ.get("OCL_ICD_FILENAMES"):
        return
    libraries = wheel_icd_libraries()
    if libraries:
        environ["OCL_ICD_FILENAMES"] = os.pathsep.join(libraries)


@functools.lru_cache(maxsize=None)
def _register_wheel_icds_once() -> None:
    """:func:`register_wheel_icds`, before this process's first use of OpenCL (the loader reads it once)."""
    register_wheel_icds()


def _cl():
    _register_wheel_icds_once()
    try:
        import pyopencl as cl
    except ImportError as exc:  # pragma: no cover - pyopencl is a hard dependency
        raise NoDeviceError(f"pyopencl is not importable ({exc}); install it with {INSTALL_HINT}") from exc
    return cl


def _all_devices() -> list:
    cl = _cl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # pyopencl raises when the ICD loader finds no platform at all
        platforms = []
    found = []
    # Platforms of one name (two PoCL builds, say) are ordered by their version string.
    for platform in sorted(platforms, key=lambda p: (p.name, p.version)):
        try:
            found.extend(sorted(platform.get_devices(), key=lambda d: d.name))
        except cl.Error:
            continue
    if not found:
        raise NoDeviceError(f"No OpenCL platform or device found. Install one, for example: {INSTALL_HINT}")
    return found


#: A kernel any OpenCL C compiler builds: what :func:`compiler_problem` builds to try a device.
PROBE_SOURCE = "__kernel void ibao_cl_probe(__global float *x) { x[get_global_id(0)] += 1.0f; }"
#: What PoCL's compiler says when its LLVM does not know the host CPU (LLVM 14, PoCL 3.0, on AMD Zen 5).
UNKNOWN_CPU_ERROR = "unknown target CPU"
UNKNOWN_CPU_HINT = (
    "this PoCL's LLVM does not know the host CPU and names it 'generic', which its compiler refuses. "
    "Install a PoCL built with a newer LLVM beside it (Debian 12: apt-get install pocl-opencl-icd; "
    "ibao_cl then chooses the PoCL device that builds), or choose another device (device= or $IBAO_CL_DEVICE)"
)
_probes: dict = {}
_probes_lock = threading.Lock()


def compiler_problem(device) -> str | None:
    """None if ``device``'s OpenCL C compiler builds :data:`PROBE_SOURCE`, else the first line of its error.

    Tried once per device and process.  A device whose compiler fails every
    build (PoCL 3.0's LLVM 14 on a CPU it does not know) is listed but not
    chosen while another device of the request builds.
    """
    key = (device.platform.name, device.platform.version, device.name)
    with _probes_lock:
        if key not in _probes:
            _probes[key] = _probe(device)
        return _probes[key]


def _probe(device) -> str | None:
    cl = _cl()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", cl.CompilerWarning)
            cl.Program(cl.Context([device]), PROBE_SOURCE).build()
    except cl.Error as exc:
        lines = [line.strip() for line in str(exc).splitlines() if "error" in line.lower()]
        return next((line for line in lines if UNKNOWN_CPU_ERROR in line), lines[0] if lines else str(exc))
    return None


def build_hint(log: str) -> str:
    """What to do about a failed build whose compiler log is ``log`` ('' when nothing is known)."""
    return UNKNOWN_CPU_HINT if UNKNOWN_CPU_ERROR in log else ""


def check_compiler(device) -> None:
    """Raise :class:`KernelBuildError`, saying what to do, if ``device``'s compiler does not build
    :data:`PROBE_SOURCE` (then no kernel of the package builds there)."""
    problem = compiler_problem(device)
    if problem is not None:
        hint = build_hint(problem) or "choose another device (device= or $IBAO_CL_DEVICE)"
        raise KernelBuildError(f"the OpenCL compiler of {_info(device).label} builds nothing ({problem}): {hint}")


def _first_that_builds(candidates: list):
    """The first of ``candidates`` whose compiler builds, else the first (its builds then say why)."""
    return next((d for d in candidates if compiler_problem(d) is None), candidates[0])


def _type_name(device) -> str:
    cl = _cl()
    for flag, name in ((cl.device_type.GPU, "GPU"), (cl.device_type.CPU, "CPU"), (cl.device_type.ACCELERATOR, "ACCELERATOR")):
        if device.type & flag:
            return name
    return "OTHER"


def _info(device) -> DeviceInfo:
    return DeviceInfo(
        platform=device.platform.name.strip(),
        name=device.name.strip(),
        type=_type_name(device),
        compute_units=int(device.max_compute_units),
        clock_mhz=int(device.max_clock_frequency),
        global_mem_bytes=int(device.global_mem_size),
        local_mem_bytes=int(device.local_mem_size),
        driver_version=device.driver_version.strip(),
        platform_version=device.platform.version.strip(),
    )


def devices() -> list[DeviceInfo]:
    """All OpenCL devices on this machine, sorted by platform and device name."""
    return [_info(d) for d in _all_devices()]


def compiler_problems() -> dict[str, str | None]:
    """Each device's label and what its compiler said to :data:`PROBE_SOURCE` (None: it builds)."""
    return {_info(d).label: compiler_problem(d) for d in _all_devices()}


def find_device(spec: str | None = None):
    """The ``pyopencl.Device`` named by ``spec``, ``$IBAO_CL_DEVICE`` or the default.

    ``spec`` is a case-insensitive substring of ``"<platform> / <device>"``
    (for example ``"pocl"``, ``"NVIDIA"``, ``"RTX 4090"``; PoCL's platform,
    "Portable Computing Language", also answers to "pocl").  Without one, the
    first GPU is chosen, else PoCL's CPU device, else the first device.
    Platform order never decides: devices are sorted by platform name and
    version, then by name.  Of the devices a request names (or, without one,
    in that order of preference) the first whose compiler builds is chosen
    (:func:`compiler_problem`): two PoCL builds side by side, one of them too
    old for this CPU, give the one that works.
    """
    found = _all_devices()
    spec = spec if spec is not None else os.environ.get(ENV_DEVICE) or None
    if spec is not None:
        if not isinstance(spec, str):
            raise InputTypeError(f"device must be a name (str), a pyopencl.Device or a Runtime, got {type(spec).__name__}")
        matches = [d for d in found if spec.lower() in _info(d).search_text]
        if not matches:
            labels = "; ".join(_info(d).label for d in found)
            raise NoDeviceError(f"No OpenCL device matches {spec!r}. Available: {labels}")
        return _first_that_builds(matches)
    gpus = [d for d in found if _type_name(d) == "GPU"]
    pocl = [d for d in found if "portable computing language" in d.platform.name.lower() or "pocl" in d.platform.name.lower()]
    others = [d for d in found if d not in gpus and d not in pocl]
    return _first_that_builds(gpus + pocl + others)


def kernel_source(name: str) -> str:
    """Text of ``kernels/<name>`` with the shared header inlined.

    Inlining (instead of ``-I``) keeps install paths out of the build options
    and makes the source text, which drivers hash for their caches, change
    whenever the header does.
    """
    root = importlib.resources.files("ibao_cl.kernels")
    try:
        source = (root / name).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"kernel source {name!r} is not in the ibao_cl.kernels package") from None
    header = (root / HEADER).read_text(encoding="utf-8")
    return re.sub(rf'^#include "{re.escape(HEADER)}"\s*$', lambda _: header, source, flags=re.M)


def _define(name: str, value) -> str:
    if isinstance(value, bool):
        value = int(value)
    if isinstance(value, float):
        return f"-D{name}={value!r}f"
    return f"-D{name}={value}"


class _ThreadState(threading.local):
    """What one thread's calls mutate: its queue, kernel objects and buffer pool."""

    def __init__(self) -> None:
        self.queue = None
        self.copy_queues: dict[str, object] = {}
        self.kernels: dict[tuple, object] = {}
        self.buffers: dict[str, object] = {}


class Runtime:
    """Context, programs and constant tables of one OpenCL device; per thread, a queue and buffers.

    Safe to share between threads: each thread gets its own profiling queue,
    kernel objects and buffer pool on first use (module docstring), so the
    public functions may be called from any number of threads at once.

    Parameters
    ----------
    device : str or pyopencl.Device, optional
        A name substring (see :func:`find_device`) or a device; default as
        :func:`find_device`.
    """

    def __init__(self, device=None) -> None:
        cl = _cl()
        self.device = device if isinstance(device, cl.Device) else find_device(device)
        self.info = _info(self.device)
        self.max_buffer_bytes = int(self.device.max_mem_alloc_size)
        self.context = cl.Context([self.device])
        self._programs: dict[tuple[str, tuple[str, ...]], object] = {}
        self._constants: dict[str, object] = {}
        self._lock = threading.Lock()
        self._thread = _ThreadState()

    @property
    def queue(self):
        """This thread's in-order profiling command queue (made on first use)."""
        state = self._thread
        if state.queue is None:
            cl = _cl()
            state.queue = cl.CommandQueue(self.context, properties=cl.command_queue_properties.PROFILING_ENABLE)
        return state.queue

    def copy_queue(self, role: str):
        """This thread's in-order profiling queue named ``role`` ("upload", "download"), beside :attr:`queue`.

        A GPU runs copy engines beside its compute units: the next frame's
        upload on one such queue and the previous frame's download on another
        overlap the kernels on :attr:`queue` (the caller orders them with
        events; one in-order queue for both directions would hold each upload
        behind the download before it, and so behind that frame's kernels).
        A CPU device runs the copies on the cores that run the kernels, where
        they change nothing measurable (README, "Datasets").
        """
        state = self._thread
        if role not in state.copy_queues:
            cl = _cl()
            state.copy_queues[role] = cl.CommandQueue(self.context,
                                                      properties=cl.command_queue_properties.PROFILING_ENABLE)
        return state.copy_queues[role]

    def __repr__(self) -> str:
        return f"Runtime({self.info.label!r}, {self.info.type})"

    @property
    def is_cpu(self) -> bool:
        return self.info.type == "CPU"

    @property
    def lanes(self) -> int:
        """The device's SIMD width in float lanes on CPUs (1 on GPUs): pixels per work-item (common.h)."""
        if not self.is_cpu:
            return 1
        width = int(self.device.native_vector_width_float or 1)
        return max((n for n in (1, 4, 8, 16) if n <= width), default=1)

    def kernel_lanes(self, kernel: str) -> int:
        """Pixels per work-item for ``kernel`` ("ssao", "ibao", "bilateral", ...) on this device.

        GPUs: 1.  CPUs: the sampling loops of SSAO and IBAO run twice the SIMD
        width (two independent register halves hide the latency of their
        divisions and square roots; measured fastest on a 2-core AVX2 EPYC),
        every other kernel the SIMD width (the bilateral filter, which reads
        its window rows as vector loads, measured fastest at 16 lanes on a
        16-wide AVX-512 Xeon: docs/PERFORMANCE.md).
        """
        native = self.lanes
        if native == 1:
            return 1
        choice = {"ssao": 2 * native, "ibao": 2 * native}.get(kernel, native)
        return min(16, max(4, choice))

    def launch_shape(self, width: int, height: int, *, lanes: int | None = None,
                     local_size: tuple[int, int] | None = None) -> LaunchShape:
        """The launch shape of an image on this device.

        ``lanes`` fixes the pixels per work-item of every kernel and
        ``local_size`` the work-group (in work-items) -- the profiler traces
        one pixel per work-item with the modelled GPU's work-group size.
        """
        if local_size is not None:
            lx, ly = (int(v) for v in local_size)
            shape = LaunchShape(int(width), int(height), (lanes or 1) * lx, ly, lanes or 1)
        else:
            shape = LaunchShape(int(width), int(height), 64 if self.is_cpu else 16, 8, lanes)
        self.check_buffer_size(shape.padded_pixels * WIDEST_TEXEL_BYTES, f"an image of {width}x{height} pixels")
        return shape

    @property
    def is_pocl(self) -> bool:
        return "portable computing language" in self.info.platform.lower()

    @property
    def is_oclgrind(self) -> bool:
        """Whether this is Oclgrind's simulator (a sanitizer, not a device for speed): images are uploaded
        whole, and programs built unoptimised, so that its checks see what the kernels do."""
        return "oclgrind" in self.info.platform.lower()

    def build_options(self, defines: dict) -> tuple[str, ...]:
        """Compiler options for ``defines`` (``-DNAME=value``), device switches included."""
        base = {"IBAO_POCL_BUILTINS": int(self.is_pocl)}
        merged = {**base, **defines}
        options = tuple(_define(k, merged[k]) for k in sorted(merged))
        # Oclgrind (21.10) checks the unoptimised kernel: its --uninitialized check stops at the `freeze`
        # instructions that clang's optimiser emits ("Unsupported instruction: freeze").
        return options + (("-cl-opt-disable",) if self.is_oclgrind else ())

    def program(self, source_name: str, defines: dict | None = None):
        """The built program of ``kernels/<source_name>`` for ``defines`` (cached)."""
        cl = _cl()
        options = self.build_options(defines or {})
        key = (source_name, options)
        with self._lock:
            if key not in self._programs:
                program = cl.Program(self.context, kernel_source(source_name))
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", cl.CompilerWarning)
                        program.build(options=list(options))
                except cl.Error as exc:
                    hint = build_hint(str(exc))
                    raise KernelBuildError(
                        f"building {source_name} with {' '.join(options)} failed on {self.info.label}:\n{exc}"
                        + (f"\n{hint}" if hint else "")
                    ) from None
                self._programs[key] = program
            return self._programs[key]

    def kernel(self, source_name: str, kernel_name: str, defines: dict | None = None):
        """This thread's kernel object of a cached program (it keeps its arguments between calls)."""
        key = (source_name, kernel_name, self.build_options(defines or {}))
        kernels = self._thread.kernels
        if key not in kernels:
            kernels[key] = _cl().Kernel(self.program(source_name, defines), kernel_name)
        return kernels[key]

    def check_buffer_size(self, nbytes: int, what: str) -> None:
        """Raise :class:`ResourceError` if one device buffer of ``nbytes`` exceeds the device's limit."""
        if nbytes > self.max_buffer_bytes:
            raise ResourceError(
                f"{what} needs a device buffer of {nbytes / 2**20:,.1f} MiB, but {self.info.label} allows at most "
                f"{self.max_buffer_bytes / 2**20:,.1f} MiB per buffer (CL_DEVICE_MAX_MEM_ALLOC_SIZE); "
                f"use a smaller image or split it into tiles"
            )

    def buffer(self, tag: str, nbytes: int):
        """This thread's read-write device buffer of ``nbytes``, reused under ``tag`` while the size stays."""
        cl = _cl()
        nbytes = max(int(nbytes), 4)
        self.check_buffer_size(nbytes, f"buffer {tag!r}")
        buffers = self._thread.buffers
        buf = buffers.get(tag)
        if buf is None or buf.size != nbytes:
            buf = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, nbytes)
            buffers[tag] = buf
        return buf

    def upload(self, tag: str, array: np.ndarray):
        """Copy a C-contiguous array into the pooled buffer ``tag``; returns ``(buffer, event)``."""
        cl = _cl()
        array = np.ascontiguousarray(array)
        buf = self.buffer(tag, array.nbytes)
        event = cl.enqueue_copy(self.queue, buf, array, is_blocking=False)
        return buf, event

    def constant(self, tag: str, array: np.ndarray):
        """A read-only device copy of a small table (sample kernels, rotation tiles), made once per content.

        Shared by all threads: the copy completes before the buffer is
        published, and nothing writes to it afterwards.
        """
        cl = _cl()
        array = np.ascontiguousarray(array)
        key = f"{tag}:{array.dtype.str}:{hashlib.blake2b(array.tobytes(), digest_size=16).hexdigest()}"
        with self._lock:
            buf = self._constants.get(key)
            if buf is None:
                flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
                buf = cl.Buffer(self.context, flags, hostbuf=array if array.nbytes else np.zeros(1, np.float32))
                self._constants[key] = buf
            return buf

    def upload_image(self, tag: str, image: np.ndarray, shape: LaunchShape, *, queue=None):
        """Copy an ``(H, W[, C])`` array into a pitched device image; returns ``(buffer, event)``.

        ``queue``: where the copy goes (default :attr:`queue`; e.g. a :meth:`copy_queue`).
        """
        cl = _cl()
        image = np.ascontiguousarray(image)
        channels = 1 if image.ndim == 2 else image.shape[2]
        item = image.itemsize * channels
        buf = self.buffer(tag, shape.pitch * shape.rows * item)
        if self.is_oclgrind:
            # Oclgrind (21.10) leaves what a rectangular write wrote marked uninitialised, and its
            # --uninitialized check then reports every read of the image: write it whole, padding zeroed.
            padded = np.zeros((shape.rows, shape.pitch) + image.shape[2:], dtype=image.dtype)
            padded[: shape.height, : shape.width] = image
            return buf, cl.enqueue_copy(queue or self.queue, buf, padded, is_blocking=False)
        event = cl.enqueue_copy(
            queue or self.queue, buf, image, buffer_origin=(0, 0), host_origin=(0, 0),
            region=(shape.width * item, shape.height), buffer_pitches=(shape.pitch * item,),
            host_pitches=(shape.width * item,), is_blocking=False,
        )
        return buf, event

    def download_image(self, buffer, shape: LaunchShape, dtype=np.float32, wait_for=None) -> np.ndarray:
        """Blocking copy of the ``(H, W)`` part of a pitched device image."""
        out, event = self.enqueue_download_image(buffer, shape, dtype, wait_for=wait_for)
        event.wait()
        return out

    def enqueue_download_image(self, buffer, shape: LaunchShape, dtype=np.float32, *, wait_for=None, queue=None):
        """Non-blocking copy of the ``(H, W)`` part of a pitched device image: ``(array, event)``.

        The array is complete once the event is; keep the event until then
        (pyopencl waits for a dropped copy's event, holding the GIL).
        """
        cl = _cl()
        out = np.empty((shape.height, shape.width), dtype=dtype)
        item = out.itemsize
        event = cl.enqueue_copy(
            queue or self.queue, out, buffer, buffer_origin=(0, 0), host_origin=(0, 0),
            region=(shape.width * item, shape.height), buffer_pitches=(shape.pitch * item,),
            host_pitches=(shape.width * item,), wait_for=wait_for, is_blocking=False,
        )
        return out, event

    def download(self, buffer, shape, dtype=np.float32, wait_for=None) -> np.ndarray:
        """Blocking copy of a whole device buffer into a new array."""
        cl = _cl()
        out = np.empty(shape, dtype=dtype)
        cl.enqueue_copy(self.queue, out, buffer, wait_for=wait_for, is_blocking=True)
        return out

    def fill_zeros(self, buffer, wait_for=None):
        """Enqueue zeroing every byte of ``buffer``; the event."""
        cl = _cl()
        return cl.enqueue_fill_buffer(self.queue, buffer, np.uint8(0), 0, buffer.size, wait_for=wait_for)

    def copy_rows(self, src, dst, *, rows: int, row_bytes: int, src_offset: int, src_pitch: int, dst_pitch: int,
                  wait_for=None):
        """Enqueue a copy of ``rows`` rows of ``row_bytes`` from ``src`` (starting ``src_offset`` bytes in,
        ``src_pitch`` bytes per row) to the start of ``dst`` (``dst_pitch`` bytes per row); the event."""
        cl = _cl()
        return cl.enqueue_copy(self.queue, dst, src, src_origin=(src_offset, 0), dst_origin=(0, 0),
                               region=(row_bytes, rows), src_pitches=(src_pitch,), dst_pitches=(dst_pitch,),
                               wait_for=wait_for)

    def run(self, kernel, ndrange, *args, wait_for=None):
        """Enqueue ``kernel(*args)`` over ``ndrange = (global_size, local_size)``; returns the event."""
        cl = _cl()
        kernel.set_args(*args)
        global_size, local_size = ndrange
        return cl.enqueue_nd_range_kernel(self.queue, kernel, global_size, local_size, wait_for=wait_for)


_RUNTIMES: dict[int, Runtime] = {}
_RUNTIMES_LOCK = threading.Lock()


def get_runtime(device=None) -> Runtime:
    """The shared :class:`Runtime` for ``device`` (a name, a ``pyopencl.Device``, a Runtime or None)."""
    if isinstance(device, Runtime):
        return device
    cl = _cl()
    dev = device if isinstance(device, cl.Device) else find_device(device)
    key = dev.int_ptr
    with _RUNTIMES_LOCK:
        if key not in _RUNTIMES:
            _RUNTIMES[key] = Runtime(dev)
        return _RUNTIMES[key]
