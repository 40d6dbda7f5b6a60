"""Depth maps in, AO images out, through OpenImageIO (and NumPy for ``.npy``).

Reading: float images (EXR, TIFF, PFM, HDR) give depth directly; integer images
(8/16-bit PNG or TIFF) hold quantised depth and need ``scale`` (world units per
integer step).  Writing: EXR float32 (or half), PNG 8/16-bit, TIFF, PFM, NPY;
every write goes to a temporary file beside the target and is renamed over it,
so a failed write never leaves a truncated file or clobbers an existing one.
SIGTERM during a write removes the temporary file before the process ends; what
a SIGKILL leaves behind is removed by the next write to the same target.
"""

from __future__ import annotations

import contextlib
import hashlib
import numbers
import os
import re
import secrets
import shutil
import signal
import socket
import stat
import threading
import time

import numpy as np

from .errors import InputError, InputTypeError

try:
    import OpenImageIO as oiio
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError('ibao_cl.io needs OpenImageIO: pip install "ibao_cl[full]"') from exc

__all__ = ["read_depth", "write_image", "DEPTH_CHANNELS", "READ_FORMATS", "WRITE_FORMATS"]

# Channel names taken for depth when no channel is asked for (compared case-insensitively
# with the last dot-separated part, so "Z", "depth.Z" and "ViewLayer.Depth" all count).
DEPTH_CHANNELS = ("z", "depth")
READ_FORMATS = (".exr", ".tif", ".tiff", ".pfm", ".hdr", ".png", ".npy")
# Extension -> (allowed bits, default bits); None stands for float32.
WRITE_FORMATS = {
    ".exr": ((None, 16, 32), None),
    ".png": ((None, 8, 16), 8),
    ".tif": ((None, 8, 16, 32), None),
    ".tiff": ((None, 8, 16, 32), None),
    ".pfm": ((None, 32), None),
    ".npy": ((None, 32), None),
}
# A temporary file whose writer cannot be asked (another host, or an older naming
# without a pid) counts as stale once it is this old.
STALE_AFTER_S = 24 * 3600


# --------------------------------------------------------------------------- reading


def read_depth(path: str | os.PathLike, *, channel: str | int | None = None, scale: float | None = None) -> np.ndarray:
    """Read a depth map as a float32 ``(H, W)`` array.

    Parameters
    ----------
    path : str or os.PathLike
        ``.exr``, ``.tif``/``.tiff``, ``.pfm``, ``.hdr``, ``.png`` or ``.npy``.
    channel : str or int, optional
        Channel to read, by name (``"Z"``, ``"depth"``, ``"R"``, ``"Y"``, ...;
        an exact match first, then a case-insensitive one) or by index into the
        channels as OpenImageIO lists them (EXR: R, G, B, A first).  Default:
        the first channel named like depth (``Z``, ``depth``, ``*.Z``), else the
        first channel.
    scale : float, optional
        World units per stored unit.  Required for integer data (8/16-bit PNG
        or TIFF, integer ``.npy``): depth = stored integer × ``scale``.  For float
        data it multiplies the values (a unit conversion).  Stored zeros stay
        zero, which docs/CONVENTIONS.md §1 reads as "no surface".

    Returns
    -------
    ndarray (H, W) float32

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    InputError
        Unsupported extension, unreadable file, unknown channel (the message
        lists the file's channels), integer data without ``scale``, ``scale``
        not finite and > 0, or a ``.npy`` array that is not 2-D (or 3-D with a
        channel axis) or holds no numbers.
    InputTypeError
        ``path`` is not a path, ``channel`` not a name or an index, ``scale``
        not a number.
    """
    path = _path(path, "depth file")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"depth file {path!r} does not exist")
    ext = os.path.splitext(path)[1].lower()
    if ext not in READ_FORMATS:
        raise InputError(
            f"depth file {path!r}: unsupported extension {ext or '(none)'!r}; expected one of {', '.join(READ_FORMATS)}"
        )
    if channel is not None and (isinstance(channel, bool) or not isinstance(channel, (str, int, np.integer))):
        raise InputTypeError(
            f"channel must be a channel name (str) or index (int), got {type(channel).__name__} {channel!r}"
        )
    if scale is not None:
        if isinstance(scale, bool) or not isinstance(scale, numbers.Real):
            raise InputTypeError(
                f"scale must be a number (world units per stored unit), got {type(scale).__name__} {scale!r}"
            )
        scale = float(scale)
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a finite number > 0 (world units per stored unit), got {scale!r}")
    reader = {".npy": _read_npy, ".pfm": _read_pfm}.get(ext, _read_oiio)
    data, is_integer = reader(path, channel)
    if is_integer and scale is None:
        raise InputError(
            f"depth file {path!r} holds integer data ({data.dtype}); pass scale= (world units per integer step) "
            f"to convert it to depth"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        depth = data.astype(np.float64) * (1.0 if scale is None else scale)
        single = np.ascontiguousarray(depth, dtype=np.float32)
    overflowed = np.isfinite(depth) & ~np.isfinite(single)
    if overflowed.any():
        raise InputError(f"depth file {path!r}: {int(overflowed.sum())} values exceed float32's range "
                         f"(largest {float(np.abs(depth[overflowed]).max()):.4g}"
                         f"{'' if scale is None else f' after scale={scale:g}'}); depth is float32")
    return single


def _path(path, what: str) -> str:
    """``path`` as a string; an :class:`InputTypeError` naming ``what`` if it is not a path."""
    try:
        return os.fspath(path)
    except TypeError:
        raise InputTypeError(f"{what} must be a path (str or os.PathLike), got {type(path).__name__}") from None


def _read_oiio(path: str, channel) -> tuple[np.ndarray, bool]:
    image = oiio.ImageInput.open(path)
    if image is None:
        reason = oiio.geterror() or "not an image OpenImageIO reads"
        raise InputError(f"depth file {path!r} could not be read: {reason}")
    try:
        spec = image.spec()
        names = tuple(spec.channelnames) or tuple(str(i) for i in range(spec.nchannels))
        index = _pick_channel(path, names, channel)
        formats = spec.channelformats or [spec.format] * spec.nchannels
        basetype = formats[index].basetype
        is_integer = basetype not in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)
        pixels = image.read_image(0, 0, index, index + 1, "unknown" if is_integer else "float")
        if pixels is None:
            raise InputError(f"depth file {path!r} could not be read: {image.geterror()}")
    finally:
        image.close()
    return pixels.reshape(spec.height, spec.width), is_integer


#: What every .npy file starts with (NumPy's format description, "npy-format").
NPY_MAGIC = b"\x93NUMPY"


def _read_npy(path: str, channel) -> tuple[np.ndarray, bool]:
    try:
        with open(path, "rb") as handle:
            magic = handle.read(len(NPY_MAGIC))
    except OSError as exc:
        raise InputError(f"depth file {path!r} could not be read: {exc.strerror or exc}") from None
    if magic != NPY_MAGIC:
        raise InputError(f"depth file {path!r} is not a NumPy .npy file (it does not start with the .npy "
                         f"header); save depth with numpy.save")
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            raise InputError(f"depth file {path!r} holds Python objects, not numbers; expected a float or "
                             f"integer array") from None
        raise InputError(f"depth file {path!r} could not be read as .npy: {exc}") from None
    except Exception as exc:
        raise InputError(f"depth file {path!r} could not be read as .npy: {exc}") from None
    if data.dtype == bool or data.dtype.kind not in "iuf":
        raise InputError(f"depth file {path!r} holds {data.dtype} data; expected float or integer depth")
    if data.ndim == 3:
        names = tuple(str(i) for i in range(data.shape[2]))
        data = data[..., _pick_channel(path, names, channel)]
    elif data.ndim != 2:
        raise InputError(f"depth file {path!r} holds an array of shape {data.shape}; expected (H, W) or (H, W, C)")
    elif channel not in (None, 0, "0"):
        raise InputError(f"depth file {path!r} has one channel; channel={channel!r} does not exist")
    return data, data.dtype.kind in "iu"


def _read_pfm(path: str, channel) -> tuple[np.ndarray, bool]:
    """Portable float map: header ``Pf``/``PF``, ``width height``, scale (< 0: little-endian),
    then float32 rows from the **bottom** row up (netpbm's PFM definition).

    Read here rather than through OpenImageIO, whose PFM row order has changed between
    versions (OIIO issues #1170, #5471 and the ``pnm:pfmflip`` option).
    """
    try:
        with open(path, "rb") as handle:
            blob = handle.read()
    except OSError as exc:
        raise InputError(f"depth file {path!r} could not be read: {exc.strerror or exc}") from None
    header, position = [], 0
    try:
        for _ in range(4):  # magic, width, height, scale: whitespace-separated tokens
            while blob[position : position + 1].isspace():
                position += 1
            end = position
            while end < len(blob) and not blob[end : end + 1].isspace():
                end += 1
            header.append(blob[position:end].decode("ascii"))
            position = end
        magic, width, height, scale = header[0], int(header[1]), int(header[2]), float(header[3])
    except (UnicodeDecodeError, ValueError, IndexError):
        raise InputError(f"depth file {path!r} could not be read: not a PFM header") from None
    channels = {"Pf": 1, "PF": 3}.get(magic)
    count = width * height * (channels or 0)
    data = blob[position + 1 : position + 1 + 4 * count]  # one whitespace byte ends the header
    if channels is None or width < 1 or height < 1 or scale == 0 or len(data) != 4 * count:
        raise InputError(f"depth file {path!r} could not be read: malformed or truncated PFM")
    pixels = np.frombuffer(data, dtype="<f4" if scale < 0 else ">f4").reshape(height, width, channels)[::-1]
    index = _pick_channel(path, ("Y",) if channels == 1 else ("R", "G", "B"), channel)
    return pixels[..., index].astype(np.float32), False


def _write_pfm(filename: str, pixels: np.ndarray) -> None:
    """Write float32 ``(H, W, 1 | 3)`` as little-endian PFM, bottom row first."""
    height, width, channels = pixels.shape
    if channels not in (1, 3):
        raise InputError(f"image file {filename!r}: PFM holds 1 or 3 channels, got {channels}")
    with open(filename, "wb") as handle:
        handle.write(f"{'Pf' if channels == 1 else 'PF'}\n{width} {height}\n-1.0\n".encode("ascii"))
        handle.write(np.ascontiguousarray(pixels[::-1], dtype="<f4").tobytes())


def _pick_channel(path: str, names: tuple[str, ...], channel) -> int:
    """Index of ``channel`` among ``names`` (see :func:`read_depth`)."""
    if channel is None:
        for i, name in enumerate(names):
            if name.rsplit(".", 1)[-1].lower() in DEPTH_CHANNELS:
                return i
        return 0
    if isinstance(channel, (int, np.integer)) and not isinstance(channel, bool):
        if 0 <= channel < len(names):
            return int(channel)
    elif isinstance(channel, str):
        if channel in names:
            return names.index(channel)
        folded = [n.lower() for n in names]
        if folded.count(channel.lower()) == 1:
            return folded.index(channel.lower())
    raise InputError(
        f"depth file {path!r} has no channel {channel!r} (channel=); its channels are {', '.join(names)}"
    )


# --------------------------------------------------------------------------- writing


def write_image(path: str | os.PathLike, ao: np.ndarray, *, bits: int | None = None) -> None:
    """Write an image (AO map, error map, contact sheet) atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; the extension picks the format: ``.exr`` (float32, or
        half with ``bits=16``), ``.png`` (8-bit default, or 16-bit),
        ``.tif``/``.tiff`` (float32 default, or 8/16-bit), ``.pfm`` (float32,
        1 or 3 channels, bottom row first as the format defines), ``.npy`` (float32).
    ao : array_like (H, W) or (H, W, C), C in 1..4
        Values; for integer formats they are clipped to ``[0, 1]`` and scaled to
        the full integer range (rounded), NaN stored as 0.
    bits : int, optional
        Bits per channel (see above).

    Raises
    ------
    InputError
        Unsupported extension or ``bits``, an array of the wrong shape, or a
        folder that does not exist (the message names it).
    InputTypeError
        ``path`` is not a path, or ``ao`` not an array of real numbers.
    OSError
        The file could not be written (e.g. a read-only folder, a full disk).
        An existing file at ``path`` is then left untouched, and no temporary
        file remains.
    """
    path = _path(path, "image file")
    ext = os.path.splitext(path)[1].lower()
    if ext not in WRITE_FORMATS:
        raise InputError(
            f"image file {path!r}: unsupported extension {ext or '(none)'!r}; "
            f"expected one of {', '.join(WRITE_FORMATS)}"
        )
    allowed, default = WRITE_FORMATS[ext]
    if bits is not None and bits not in allowed:
        shown = ", ".join("None" if b is None else str(b) for b in allowed)
        raise InputError(f"image file {path!r}: bits={bits!r} is not available for {ext}; choose from {shown}")
    bits = default if bits is None else bits
    pixels = _encode(path, ao, ext, bits)
    if ext == ".pfm" and pixels.shape[2] not in (1, 3):
        raise InputError(f"image file {path!r}: PFM holds 1 or 3 channels, got {pixels.shape[2]}")
    with atomic_write(path) as temporary:
        if ext == ".npy":
            with open(temporary, "wb") as handle:
                np.save(handle, pixels[..., 0] if pixels.shape[2] == 1 else pixels)
        elif ext == ".pfm":
            _write_pfm(temporary, pixels)
        else:
            _write_oiio(temporary, pixels, ext, bits)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike):
    """Write a file atomically: yields a temporary path beside ``path``, renamed onto it on success.

    On any failure the temporary file is removed and an existing ``path`` is
    left untouched; a replaced file keeps its permissions.  SIGTERM during the
    write (main thread, default handler) removes the temporary file, then ends
    the process as SIGTERM would have.  Temporary files of ``path`` left by a
    process that died (SIGKILL, power loss) are removed first.  A folder of
    ``path`` that does not exist (or is not a folder) raises :class:`InputError`
    naming it, before anything is made.
    """
    path = _path(path, "file")
    folder = os.path.dirname(path)
    if folder and not os.path.isdir(folder):
        what = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise InputError(f"file {path!r} cannot be written: the folder {folder!r} {what}")
    _remove_stale_temporaries(path)
    with _cleanup_on_sigterm() as in_flight:
        temporary = _reserve_temporary(path, os.path.splitext(path)[1].lower(), in_flight)
        try:
            yield temporary
            if os.path.isfile(path):
                shutil.copymode(path, temporary)
            os.replace(temporary, path)
        except BaseException as exc:
            _remove_quietly(temporary)
            if isinstance(exc, OSError):
                raise OSError(f"file {path!r} could not be written: {exc}") from exc
            raise
        finally:
            in_flight.discard(temporary)


def _encode(path: str, ao, ext: str, bits: int | None) -> np.ndarray:
    """``ao`` as a C-contiguous ``(H, W, C)`` array of the storage type."""
    try:
        data = np.asarray(ao)
    except Exception as exc:
        raise InputTypeError(f"image for {path!r} must be a numeric array: {exc}") from None
    if data.dtype == bool or data.dtype.kind not in "iuf":
        raise InputTypeError(f"image for {path!r} must hold real numbers, got dtype {data.dtype}")
    if data.ndim == 2:
        data = data[..., None]
    if data.ndim != 3 or not 1 <= data.shape[2] <= 4 or data.shape[0] < 1 or data.shape[1] < 1:
        raise InputError(f"image for {path!r} must have shape (H, W) or (H, W, C) with C in 1..4, got {np.shape(ao)}")
    if bits in (8, 16):
        top = (1 << bits) - 1
        scaled = np.nan_to_num(np.clip(data.astype(np.float64), 0.0, 1.0), nan=0.0) * top
        return np.ascontiguousarray(np.rint(scaled), dtype=np.uint8 if bits == 8 else np.uint16)
    return np.ascontiguousarray(data, dtype=np.float32)


def _write_oiio(filename: str, pixels: np.ndarray, ext: str, bits: int | None) -> None:
    storage = {8: oiio.UINT8, 16: oiio.HALF if ext == ".exr" else oiio.UINT16}.get(bits, oiio.FLOAT)
    height, width, channels = pixels.shape
    spec = oiio.ImageSpec(width, height, channels, storage)
    spec.channelnames = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}[channels]
    output = oiio.ImageOutput.create(filename)
    if output is None:
        raise OSError(oiio.geterror() or f"no writer for {ext}")
    if not output.open(filename, spec):
        raise OSError(output.geterror() or "could not open for writing")
    # OIIO reads a 2-D array as (H, W·C) wrongly: always hand it (H, W, C).
    written = output.write_image(pixels)
    closed = output.close()
    if not (written and closed):
        raise OSError(output.geterror() or "write failed")


# --------------------------------------------------------------------------- temporary files


def _host_tag() -> str:
    """Six hex digits naming this host, so that a pid is only ever checked where it lives."""
    return hashlib.sha256(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:6]


def _reserve_temporary(path: str, ext: str, in_flight: set) -> str:
    """Create an empty, uniquely named file beside ``path`` with extension ``ext``; add it to ``in_flight``.

    Named ``.<name>.<host>-<pid>.<8 hex>.tmp<ext>`` (see :func:`_stale_temporaries`),
    and in ``in_flight`` from before it exists, so that no signal finds it unlisted.
    Created with mode 0o666 so the umask decides its permissions, as for any new file.
    """
    folder, name = os.path.split(os.path.abspath(path))
    for _ in range(100):
        candidate = os.path.join(folder, f".{name}.{_host_tag()}-{os.getpid()}.{secrets.token_hex(4)}.tmp{ext}")
        in_flight.add(candidate)
        try:
            os.close(os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return candidate
        except FileExistsError:
            in_flight.discard(candidate)
            continue
        except OSError as exc:
            in_flight.discard(candidate)
            raise OSError(f"image file {path!r} could not be written: {exc.strerror or exc}") from exc
    raise OSError(f"image file {path!r}: could not create a temporary file in {folder!r}")


def _temporary_pattern(path: str) -> re.Pattern:
    """Names :func:`_reserve_temporary` gives for ``path``, and the older ``.<name>.<8 hex>.tmp<ext>``."""
    name = os.path.basename(path)
    ext = os.path.splitext(path)[1].lower()
    owner = r"(?:(?P<host>[0-9a-f]{6})-(?P<pid>[1-9][0-9]{0,9})\.)?"
    return re.compile(re.escape(f".{name}.") + owner + r"[0-9a-f]{8}\.tmp" + re.escape(ext))


def _stale_temporaries(path: str) -> list[str]:
    """Temporary files of ``path`` whose writer is gone.

    One counts only if its name matches :func:`_temporary_pattern` exactly, it
    is a regular file (not a link) owned by this user, and either its pid ran
    on this host and is not alive, or it is older than :data:`STALE_AFTER_S`.
    """
    folder = os.path.dirname(os.path.abspath(path))
    pattern, host = _temporary_pattern(path), _host_tag()
    now, stale = time.time(), []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []  # the write itself will report the folder
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None:
            continue
        try:
            info = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if not stat.S_ISREG(info.st_mode) or (hasattr(os, "getuid") and info.st_uid != os.getuid()):
            continue
        ours_here = match["host"] == host and match["pid"] is not None
        if (ours_here and not _alive(int(match["pid"]))) or now - info.st_mtime > STALE_AFTER_S:
            stale.append(entry.path)
    return stale


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (True where that cannot be told)."""
    if os.name != "posix":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True  # another user's process, or a pid too large to ask about
    return True


def _remove_stale_temporaries(path: str) -> None:
    for filename in _stale_temporaries(path):
        _remove_quietly(filename)


# Temporary files being written now, removed by the SIGTERM handler; shared by every thread.
_IN_FLIGHT: set[str] = set()


@contextlib.contextmanager
def _cleanup_on_sigterm():
    """Yield the set of in-flight temporary files; SIGTERM meanwhile removes them and ends the process.

    The handler is installed only from the main thread (the only one that may),
    only over the default handler (an application's own handler, or SIGTERM
    ignored, is left alone: its exceptions reach the writer's cleanup), and
    only by the outermost write; the default is restored afterwards.
    """
    install = (
        hasattr(signal, "SIGTERM")
        and threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    )
    if install:
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield _IN_FLIGHT
    finally:
        if install and signal.getsignal(signal.SIGTERM) is _on_sigterm:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _on_sigterm(signum, frame) -> None:
    """Remove the in-flight temporary files, then die of the signal as the default handler would."""
    for filename in list(_IN_FLIGHT):
        _remove_quietly(filename)
    signal.signal(signum, signal.SIG_DFL)
    signal.raise_signal(signum)


def _remove_quietly(filename: str) -> None:
    try:
        os.remove(filename)
    except OSError:
        pass
