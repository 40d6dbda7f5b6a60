"""Mesh files: one triangle mesh in world space from any format trimesh reads, within limits.

``load(path)`` reads OBJ, PLY, STL, OFF, GLB/GLTF, or a ``.zip`` holding one
of them.  A zip is read within limits (bytes, members, compression ratio;
``MAX_ARCHIVE_*``) and only inside itself, and a glTF's layout (accessors,
buffer views, buffers) is checked against the data it really holds before
trimesh reads it, so that a hostile file fails fast, small and clearly.
:mod:`ibao_cl.scenes` builds scenes from what it returns.
"""

from __future__ import annotations

import base64
import binascii
import importlib.util
import io
import json
import numbers
import os
import posixpath
import struct
import urllib.parse
import zipfile
import zlib
from pathlib import Path

import numpy as np

try:
    import trimesh
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError('ibao_cl.meshfile needs trimesh: pip install "ibao_cl[full]"') from exc

from .errors import IbaoError, InputError, ResourceError

__all__ = ["load", "MESH_FORMATS", "MAX_ARCHIVE_BYTES", "MAX_ARCHIVE_BYTES_VARIABLE"]

# Mesh formats accepted by load(); the loaders trimesh has for them.
MESH_FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf")
GLTF_FORMATS = ("gltf", "glb")
ARCHIVE_FORMATS = ("zip",)

# The byte cap of load(): what an archive may make it decompress, what a glTF's accessors may
# declare, what its buffer files may hold, and what a scene graph's instances may flatten to.
MAX_ARCHIVE_BYTES = 2 << 30  # load(max_bytes=) or the variable below
MAX_ARCHIVE_BYTES_VARIABLE = "IBAO_CL_MAX_ARCHIVE_BYTES"
MAX_ARCHIVE_MEMBERS = 10_000  # entries of the central directory
MAX_DIRECTORY_BYTES = 4 << 20  # size of the central directory, which zipfile parses whole
MAX_COMPRESSION_RATIO = 100  # uncompressed : compressed, for members larger than RATIO_FLOOR
RATIO_FLOOR = 16 << 20
# zipfile bounds the output of each read for these; bzip2 can expand a 4 KiB read to gigabytes.
READABLE_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate", zipfile.ZIP_LZMA: "lzma"}
READ_CHUNK = 1 << 20
OUTSIDE = "an absolute path, or '..' climbing out of it; only files inside the archive are read"

# glTF 2.0 layout (an accessor bomb -- millions of elements declared, no data behind them -- must fail fast).
MAX_ZERO_FILLED_ELEMENTS = 1 << 20  # elements of accessors without a bufferView, in all (trimesh zero-fills them)
GLTF_COMPONENTS = {5120: ("int8", 1), 5121: ("uint8", 1), 5122: ("int16", 2), 5123: ("uint16", 2),
                   5125: ("uint32", 4), 5126: ("float32", 4)}  # componentType -> (name, bytes)
GLTF_TYPES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}  # type -> components
GLB_JSON, GLB_BIN = 0x4E4F534A, 0x004E4942  # chunk types "JSON", "BIN\0"
DRACO = "KHR_draco_mesh_compression"


# --------------------------------------------------------------------------- loading


def load(path: str | os.PathLike, *, max_bytes: int | None = None) -> trimesh.Trimesh:
    """Load a mesh file as one triangle mesh in world space.

    Parameters
    ----------
    path : str or os.PathLike
        An OBJ (its MTL is ignored), PLY, STL, OFF, GLB or GLTF file, or a
        ``.zip`` archive holding exactly one such file (and whatever it
        references, e.g. a GLTF's buffers).
    max_bytes : int, optional
        The byte cap: the most uncompressed bytes to read from an archive (the
        mesh and the buffers it references together), the most bytes a glTF's
        accessors may declare in all, and its buffer files hold, and the most
        bytes (float64 vertices and int64 faces) a scene graph that instances
        its meshes may flatten to.  Default: the environment variable
        ``IBAO_CL_MAX_ARCHIVE_BYTES`` if set, else :data:`MAX_ARCHIVE_BYTES`
        (2 GiB).  Checked on declared sizes before reading, and for archives
        enforced while decompressing.

    Returns
    -------
    trimesh.Trimesh
        All triangle geometry of the file, scene-graph transforms applied,
        concatenated into one unprocessed mesh (vertices float64, in the file's
        units).  Faces with non-finite or repeated vertex indices are dropped.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    InputError
        The extension is not a supported format, the file cannot be parsed, or
        it holds no triangles; an archive member or a glTF URI points outside
        the archive (or, for a glTF file, outside its folder); a glTF accessor,
        buffer view or buffer reaches past the data behind it.
    ResourceError
        An archive needs more than ``max_bytes``, holds more than
        :data:`MAX_ARCHIVE_MEMBERS` members, or expands more than
        :data:`MAX_COMPRESSION_RATIO` : 1 (a zip bomb); a glTF's accessors
        declare more than ``max_bytes``, or those without a bufferView (which
        would be filled with zeros) more than :data:`MAX_ZERO_FILLED_ELEMENTS`
        elements; the instanced scene graph flattens to more than ``max_bytes``.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"mesh file {path!r} does not exist")
    ext = _extension(path)
    if ext not in MESH_FORMATS + ARCHIVE_FORMATS:
        raise InputError(
            f"mesh file {path!r}: unknown format {ext or '(no extension)'!r}; "
            f"expected one of {', '.join(MESH_FORMATS + ARCHIVE_FORMATS)}"
        )
    limit = _archive_limit(max_bytes)
    if ext in ARCHIVE_FORMATS:
        return _load_zip(path, limit)
    if ext in GLTF_FORMATS:
        return _load_gltf_file(path, ext, limit)
    return _parse(path, lambda: trimesh.load_scene(path, file_type=ext, **_loader_options(ext)), limit)


def _extension(name: str) -> str:
    return os.path.splitext(name)[1].lower().lstrip(".")


def _loader_options(ext: str) -> dict:
    options = {"process": False}
    if ext in ("obj", "gltf", "glb"):
        options["skip_materials"] = True  # MTL files, textures and images are not needed for AO
    return options


def _archive_limit(max_bytes) -> int:
    """``max_bytes``, else the environment variable, else the default: a whole number of bytes >= 1."""
    name, value = "max_bytes", max_bytes
    if value is None:
        name, value = MAX_ARCHIVE_BYTES_VARIABLE, os.environ.get(MAX_ARCHIVE_BYTES_VARIABLE, "").strip()
        if not value:
            return MAX_ARCHIVE_BYTES
        value = int(value) if value.isdigit() else value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError(f"{name} must be a whole number of bytes >= 1, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- zip archives


def _load_zip(path: str, max_bytes: int) -> trimesh.Trimesh:
    _check_directory(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(f"mesh file {path!r} is not a readable zip archive: {exc}") from None
    with archive:
        member = _mesh_member(path, archive).filename
        name = _member_path(member)
        if name is None:
            raise InputError(f"mesh file {path!r}: member {member!r} lies outside the archive ({OUTSIDE})")
        reader = _ArchiveReader(path, archive, max_bytes)
        data = reader.read(name)
        resolver = _ArchiveResolver(reader, member, posixpath.dirname(name))  # for a glTF's buffers
        ext, label = _extension(name), f"{path}!{member}"
        if ext in GLTF_FORMATS:
            _check_gltf(label, io.BytesIO(data), ext, resolver, max_bytes)
        return _parse(
            label,
            lambda: trimesh.load_scene(io.BytesIO(data), file_type=ext, resolver=resolver, **_loader_options(ext)),
            max_bytes,
            resolver,
        )


def _mesh_member(path: str, archive: zipfile.ZipFile) -> zipfile.ZipInfo:
    """The one member of ``archive`` that is a mesh file."""
    infos = archive.infolist()
    if len(infos) > MAX_ARCHIVE_MEMBERS:
        raise ResourceError(f"mesh file {path!r} holds {len(infos)} members; the limit is {MAX_ARCHIVE_MEMBERS}")
    files = [info for info in infos if not info.is_dir() and not _basename(info.filename).startswith(".")]
    meshes = [info for info in files if _extension(info.filename) in MESH_FORMATS]
    if len(meshes) == 1:
        return meshes[0]
    found = ", ".join(info.filename for info in meshes) if meshes else "none"
    nested = [info.filename for info in files if _extension(info.filename) in ARCHIVE_FORMATS]
    hint = f" (archives inside it, such as {nested[0]!r}, are not opened)" if nested and not meshes else ""
    raise InputError(
        f"mesh file {path!r}: a zip archive must hold exactly one mesh ({', '.join(MESH_FORMATS)}); "
        f"found {found}{hint}"
    )


def _basename(name: str) -> str:
    return name.replace("\\", "/").rsplit("/", 1)[-1]


def _check_directory(path: str) -> None:
    """Refuse an archive whose central directory is too large to parse, before zipfile parses it."""
    members, size = _directory_extent(path)
    if members > MAX_ARCHIVE_MEMBERS:
        raise ResourceError(f"mesh file {path!r} declares {members} members; the limit is {MAX_ARCHIVE_MEMBERS}")
    if size > MAX_DIRECTORY_BYTES:
        raise ResourceError(
            f"mesh file {path!r} has a central directory of {_size(size)}; the limit is {_size(MAX_DIRECTORY_BYTES)}"
        )


def _directory_extent(path: str) -> tuple[int, int]:
    """(member count, central directory bytes) that the end records of zip ``path`` declare.

    The larger of the classic and the zip64 figures, as zipfile may use either;
    ``(0, 0)`` when there is no end record (zipfile then reports the archive as broken).
    """
    with open(path, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        # zip64 record (56) and locator (20), end record (22) and the longest comment
        handle.seek(max(0, handle.tell() - (56 + 20 + 22 + 0xFFFF)))
        tail = handle.read()
    end = tail.rfind(b"PK\x05\x06")
    if end < 0 or len(tail) - end < 22:
        return 0, 0
    members, size = struct.unpack_from("<HI", tail, end + 10)
    locator, record = end - 20, end - 20 - 56  # zipfile looks for zip64 records just there
    if record >= 0 and tail[locator : locator + 4] == b"PK\x06\x07" and tail[record : record + 4] == b"PK\x06\x06":
        members64, size64 = struct.unpack_from("<QQ", tail, record + 32)
        members, size = max(members, members64), max(size, size64)
    return members, size


def _size(count: int) -> str:
    """A byte count for messages: ``"3.0 GiB (3221225472 bytes)"``."""
    for unit, shift in (("GiB", 30), ("MiB", 20), ("KiB", 10)):
        if count >= 1 << shift:
            return f"{count / (1 << shift):.1f} {unit} ({count} bytes)"
    return f"{count} bytes"


class _ArchiveReader:
    """Reads members of one open zip archive, at most ``max_bytes`` uncompressed bytes in all.

    Parameters
    ----------
    path : str
        The archive's file name, for messages.
    archive : zipfile.ZipFile
        The open archive.
    max_bytes : int
        Budget of uncompressed bytes for every member read, together.
    """

    def __init__(self, path: str, archive: zipfile.ZipFile, max_bytes: int):
        self.path, self.archive, self.max_bytes = path, archive, max_bytes
        self.used = 0
        self.cache: dict[str, bytes] = {}
        self.members: dict[str, zipfile.ZipInfo] = {}  # normalised name -> member, for names inside
        for info in archive.infolist():
            name = _member_path(info.filename)
            if name is not None and not info.is_dir():
                self.members.setdefault(name, info)

    def read(self, name: str) -> bytes:
        """The uncompressed bytes of member ``name`` (normalised), counted against the budget once."""
        if name not in self.cache:
            info = self.members[name]
            self._check_declared(info)
            data = self._read_capped(info, self.max_bytes - self.used)
            self.used += len(data)
            self.cache[name] = data
        return self.cache[name]

    def _check_declared(self, info: zipfile.ZipInfo) -> None:
        label = f"mesh file {self.path!r}: member {info.filename!r}"
        if info.compress_type not in READABLE_METHODS:
            raise InputError(
                f"{label} uses zip compression method {info.compress_type}; "
                f"expected one of {', '.join(READABLE_METHODS.values())} (re-create the archive with deflate)"
            )
        need = self.used + info.file_size
        if need > self.max_bytes:
            raise ResourceError(
                f"{label} declares {_size(info.file_size)} uncompressed, {_size(need)} read in all; the limit is "
                f"{_size(self.max_bytes)} (pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
            )
        ratio = info.file_size / max(info.compress_size, 1)
        if info.file_size > RATIO_FLOOR and ratio > MAX_COMPRESSION_RATIO:
            raise ResourceError(
                f"{label} would expand {_size(info.compress_size)} to {_size(info.file_size)} ({ratio:.0f}:1); "
                f"members over {_size(RATIO_FLOOR)} may expand at most {MAX_COMPRESSION_RATIO}:1 (a zip bomb?) "
                f"-- extract it and load the mesh file itself if it is genuine"
            )

    def _read_capped(self, info: zipfile.ZipInfo, budget: int) -> bytes:
        """Decompress ``info`` in chunks; refuse it once it yields more than ``budget`` bytes."""
        label = f"mesh file {self.path!r}: member {info.filename!r}"
        chunks, total = [], 0
        try:
            with self.archive.open(info) as stream:
                while chunk := stream.read(min(READ_CHUNK, budget + 1 - total)):
                    chunks.append(chunk)
                    total += len(chunk)
                    if total > budget:
                        raise ResourceError(
                            f"{label} expands past {_size(budget)} (more than it declares); the limit is "
                            f"{_size(self.max_bytes)} (pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
                        )
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, RuntimeError, NotImplementedError) as exc:
            raise InputError(f"{label} could not be decompressed: {exc}") from None
        return b"".join(chunks)


def _member_path(name: str, folder: str = "") -> str | None:
    """Path ``name``, relative to ``folder`` of the archive, normalised (``a/./b/../c`` -> ``a/c``).

    None if it is absolute (``/x``, ``C:x``, ``\\\\server``) or climbs out of the archive with ``..``.
    """
    name = name.replace("\\", "/")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):  # POSIX root or a drive letter
        return None
    normal = posixpath.normpath(posixpath.join(folder, name))
    if normal == ".." or normal.startswith("../"):
        return None
    return normal


class _ArchiveResolver(trimesh.resolvers.Resolver):
    """What a glTF (or any loader) references, read from the archive through an :class:`_ArchiveReader`.

    URIs are relative to ``folder``, the folder of member ``mesh`` inside the
    archive; the first refusal is kept in ``error``, for when the loader wraps it.
    """

    def __init__(self, reader: _ArchiveReader, mesh: str, folder: str):
        self.reader, self.mesh, self.folder = reader, mesh, "" if folder == "." else folder
        self.error: Exception | None = None

    def get(self, uri) -> bytes:
        try:
            return self.reader.read(self._member(uri))
        except IbaoError as exc:
            self.error = self.error or exc
            raise

    def size(self, uri) -> int:
        """The uncompressed size member ``uri`` declares (the reader refuses it if it yields more)."""
        return self.reader.members[self._member(uri)].file_size

    def _member(self, uri) -> str:
        """The normalised member name that ``uri`` refers to."""
        uri = uri.decode("utf-8", "replace") if isinstance(uri, bytes) else str(uri)
        label = f"mesh file {self.reader.path!r}: {self.mesh!r} references {uri!r}"
        if len(urllib.parse.urlsplit(uri).scheme) > 1:  # http:, file:, data: without base64 (C: is a drive)
            raise InputError(f"{label}, a URL; only files inside the archive are read")
        for candidate in dict.fromkeys((urllib.parse.unquote(uri), uri)):  # glTF URIs are percent-encoded
            name = _member_path(candidate, self.folder)
            if name is None:
                raise InputError(f"{label}, which lies outside the archive ({OUTSIDE})")
            if name in self.reader.members:
                return name
        raise InputError(f"{label}, which the archive does not hold")

    def keys(self):
        prefix = f"{self.folder}/" if self.folder else ""
        return [name[len(prefix) :] for name in self.reader.members if name.startswith(prefix)]

    def namespaced(self, namespace: str) -> "_ArchiveResolver":
        return _ArchiveResolver(self.reader, self.mesh, posixpath.join(self.folder, namespace))

    def write(self, name: str, data) -> None:
        raise InputError(f"mesh file {self.reader.path!r} is read-only; cannot write {name!r}")


# --------------------------------------------------------------------------- glTF layout


def _load_gltf_file(path: str, ext: str, max_bytes: int) -> trimesh.Trimesh:
    resolver = _FolderResolver(path, max_bytes)
    try:
        handle = open(path, "rb")
    except OSError as exc:
        raise InputError(f"mesh file {path!r} could not be read: {exc.strerror or exc}") from None
    with handle:
        _check_gltf(path, handle, ext, resolver, max_bytes)
    return _parse(
        path,
        lambda: trimesh.load_scene(path, file_type=ext, resolver=resolver, **_loader_options(ext)),
        max_bytes,
        resolver,
    )


class _FolderResolver(trimesh.resolvers.FilePathResolver):
    """A glTF file's buffers, read from beside it: regular files inside its folder, ``max_bytes`` in all.

    Names are looked up as trimesh's own resolver does (the name, without a
    leading ``/``, its last part), percent-decoded first; the first refusal is
    kept in ``error``, for when the loader wraps it.
    """

    def __init__(self, path: str, max_bytes: int, folder: str | None = None):
        super().__init__(folder or path)
        self.path, self.max_bytes = path, max_bytes
        self.used = 0
        self.error: Exception | None = None

    def get(self, name) -> bytes:
        try:
            found = self._file(name)
            size = found.stat().st_size
            if self.used + size > self.max_bytes:
                raise ResourceError(self._over(name, self.used + size))
            with open(found, "rb") as handle:
                data = handle.read(self.max_bytes - self.used + 1)
            if self.used + len(data) > self.max_bytes:  # it grew since
                raise ResourceError(self._over(name, self.used + len(data)))
            self.used += len(data)
            return data
        except IbaoError as exc:
            self.error = self.error or exc
            raise
        except OSError as exc:
            raise InputError(f"mesh file {self.path!r}: {name!r} could not be read: {exc.strerror or exc}") from None

    def size(self, name) -> int:
        """The size in bytes of the file ``name`` refers to."""
        try:
            return self._file(name).stat().st_size
        except OSError as exc:
            raise InputError(f"mesh file {self.path!r}: {name!r} could not be read: {exc.strerror or exc}") from None

    def namespaced(self, namespace: str) -> "_FolderResolver":
        return _FolderResolver(self.path, self.max_bytes, os.path.join(self.parent, namespace))

    def write(self, name: str, data) -> None:
        raise InputError(f"mesh file {self.path!r}: loading writes nothing; cannot write {name!r}")

    def _over(self, name, need: int) -> str:
        return (f"mesh file {self.path!r}: its buffers, {name!r} the last, hold {_size(need)} in all; the limit is "
                f"{_size(self.max_bytes)} (pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})")

    def _file(self, name) -> Path:
        name = name.decode("utf-8", "replace") if isinstance(name, bytes) else str(name)
        label = f"mesh file {self.path!r} references {name!r}"
        if len(urllib.parse.urlsplit(name).scheme) > 1:  # http:, file:, data: without base64 (C: is a drive)
            raise InputError(f"{label}, a URL; only files beside it are read")
        escaped = False
        for spelling in dict.fromkeys((urllib.parse.unquote(name), name)):  # glTF URIs are percent-encoded
            stripped = spelling.strip()
            for candidate in dict.fromkeys((stripped, stripped.lstrip("/"), os.path.split(spelling)[-1])):
                try:
                    found = self.absolute(candidate)
                except (ValueError, OSError):
                    escaped = True
                    continue
                try:
                    exists = found.exists()
                except OSError:  # a name too long, say
                    continue
                if exists:
                    if not found.is_file():
                        raise InputError(f"{label}, which is not a regular file")
                    return found
        where = "which lies outside its folder" if escaped else "which does not exist"
        raise InputError(f"{label}, {where} ({self.parent!r})")


def _check_gltf(label: str, stream, ext: str, resolver, max_bytes: int) -> None:
    """Refuse a glTF or GLB whose layout asks for more than the data behind it, before trimesh reads it.

    Every buffer must hold the bytes its ``byteLength`` declares (the GLB's BIN
    chunk, a ``data:`` URI, or a file that ``resolver.size`` measures), every
    bufferView must lie inside its buffer and every accessor inside its
    bufferView; accessors without one (trimesh fills them with zeros) may hold
    :data:`MAX_ZERO_FILLED_ELEMENTS` elements in all.  All accessors together
    may declare at most ``max_bytes``, the accessors the primitives read
    (summed over the primitives, as trimesh builds a mesh of each) as many, and
    the buffer files hold as many.
    """
    files = []  # sizes of the buffer files
    if ext == "glb":
        header, sizes = _glb_layout(label, stream, resolver, files)
    else:
        header = _gltf_json(label, stream.read(), "the file")
        sizes = []
        for index, uri in enumerate(_uris(label, header)):
            if uri is None:
                raise InputError(f"mesh file {label!r}: buffer {index} has no uri; a .gltf names every buffer")
            sizes.append(_uri_size(label, index, uri, resolver, files))
    external = sum(files)
    if external > max_bytes:
        raise ResourceError(
            f"mesh file {label!r}: its buffer files hold {_size(external)} in all; the limit is {_size(max_bytes)} "
            f"(pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
        )
    _check_layout(label, header, sizes, max_bytes)


def _gltf_json(label: str, raw: bytes, where: str) -> dict:
    try:
        header = json.loads(raw)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise InputError(f"mesh file {label!r} could not be read: {where} is not glTF JSON ({exc})") from None
    if not isinstance(header, dict):
        raise InputError(f"mesh file {label!r} could not be read: {where} is not glTF JSON (not an object)")
    return header


def _entries(label: str, header: dict, key: str) -> list:
    """``header[key]``: a list of objects (empty if absent)."""
    entries = header.get(key, [])
    if not isinstance(entries, list) or not all(isinstance(entry, dict) for entry in entries):
        raise InputError(f"mesh file {label!r}: glTF {key!r} must be a list of objects")
    return entries


def _uris(label: str, header: dict) -> list:
    """Each buffer's ``uri`` (None where it has none)."""
    uris = [buffer.get("uri") for buffer in _entries(label, header, "buffers")]
    for index, uri in enumerate(uris):
        if uri is not None and not isinstance(uri, str):
            raise InputError(
                f"mesh file {label!r}: buffer {index} has a uri of {type(uri).__name__}; expected a string"
            )
    return uris


def _uri_size(label: str, index: int, uri: str, resolver, files: list) -> int:
    """Bytes behind buffer ``index``'s ``uri``: a base64 ``data:`` URI decoded (as trimesh does), else a file.

    The size of a file is also appended to ``files``.
    """
    start = uri.find("base64,")
    if start < 0:
        files.append(resolver.size(uri))
        return files[-1]
    try:
        return len(base64.b64decode(uri[start + 7 :]))
    except (binascii.Error, ValueError) as exc:
        raise InputError(f"mesh file {label!r}: buffer {index}'s data URI is not valid base64 ({exc})") from None


def _glb_layout(label: str, stream, resolver, files: list) -> tuple[dict, list]:
    """The JSON of a GLB container and the bytes behind each buffer, in the order trimesh assigns them.

    trimesh (``load_glb``) takes the buffers in turn while the stream holds
    less than the header's length past the JSON chunk: one with a ``uri`` is
    read through the resolver, one without takes the next chunk -- and only a
    BIN chunk yields data, an unknown chunk is skipped; further BIN chunks follow.
    """
    stream.seek(0, os.SEEK_END)
    end = stream.tell()
    stream.seek(0)
    head = stream.read(20)
    if len(head) < 20 or head[:4] != b"glTF":
        raise InputError(f"mesh file {label!r} could not be read: not a GLB file (no 'glTF' header)")
    version, length, json_length, json_type = struct.unpack_from("<IIII", head, 4)
    if version != 2:
        raise InputError(f"mesh file {label!r} could not be read: GLB version {version}; only glTF 2.0 is read")
    if json_type != GLB_JSON:
        raise InputError(f"mesh file {label!r} could not be read: the GLB's first chunk is not its JSON")
    if 20 + json_length > end:
        raise InputError(
            f"mesh file {label!r} could not be read: its JSON chunk declares {_size(json_length)}, "
            f"the file holds {_size(end - 20)} after the header"
        )
    header = _gltf_json(label, stream.read(json_length), "the GLB's JSON chunk")
    uris = _uris(label, header)
    start = position = 20 + json_length
    sizes, pending = [], list(enumerate(uris))
    while position - start < length:
        if pending:
            index, uri = pending.pop(0)
            if uri is not None:
                sizes.append(_uri_size(label, index, uri, resolver, files))
                continue
        if position + 8 > end:
            break
        stream.seek(position)
        chunk_length, chunk_type = struct.unpack("<II", stream.read(8))
        position += 8
        if position + chunk_length > end:
            raise InputError(
                f"mesh file {label!r} could not be read: a chunk at byte {position - 8} declares "
                f"{_size(chunk_length)}, the file holds {_size(end - position)} after its header"
            )
        position += chunk_length
        if chunk_type == GLB_BIN:
            sizes.append(chunk_length)
    return header, sizes


def _whole(label: str, what: str, value, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise InputError(f"mesh file {label!r}: {what} must be a whole number >= {minimum}, got {value!r}")
    return value


def _draco_accessors(label: str, header: dict) -> set:
    """Accessors that trimesh's Draco decoder fills (when DracoPy is installed), the rest of their primitive's."""
    filled = set()
    for mesh in _entries(label, header, "meshes"):
        primitives = mesh.get("primitives", [])
        for primitive in primitives if isinstance(primitives, list) else []:
            if isinstance(primitive, dict) and DRACO in (primitive.get("extensions") or {}):
                attributes = primitive.get("attributes")
                filled.update(attributes.values() if isinstance(attributes, dict) else ())
                filled.add(primitive.get("indices"))
    return filled


def _check_layout(label: str, header: dict, sizes: list, max_bytes: int) -> None:
    """The checks of :func:`_check_gltf` on the parsed JSON, with ``sizes`` the bytes behind each buffer."""
    buffers = []
    for index, buffer in enumerate(_entries(label, header, "buffers")):
        length = _whole(label, f"buffer {index}'s byteLength", buffer.get("byteLength"))
        present = sizes[index] if index < len(sizes) else None
        if present is None or length > present:
            holds = "no data" if present is None else _size(present)
            raise InputError(
                f"mesh file {label!r}: buffer {index} declares {_size(length)}, but the file holds {holds} for it"
            )
        buffers.append(length)
    views = []
    for index, view in enumerate(_entries(label, header, "bufferViews")):
        what = f"bufferView {index}"
        buffer = _whole(label, f"{what}'s buffer", view.get("buffer"))
        if buffer >= len(buffers):
            raise InputError(f"mesh file {label!r}: {what} refers to buffer {buffer}; the file has {len(buffers)}")
        offset = _whole(label, f"{what}'s byteOffset", view.get("byteOffset", 0))
        length = _whole(label, f"{what}'s byteLength", view.get("byteLength"))
        stride = view.get("byteStride")
        stride = None if stride is None else _whole(label, f"{what}'s byteStride", stride, 1)
        if offset + length > buffers[buffer]:
            raise InputError(
                f"mesh file {label!r}: {what} spans bytes {offset} to {offset + length} of buffer {buffer}, "
                f"which holds {_size(buffers[buffer])}"
            )
        views.append((length, stride))
    draco = _draco_accessors(label, header)
    decoded = draco if importlib.util.find_spec("DracoPy") is not None else set()  # else trimesh leaves zeros
    declared = zero_filled = 0
    accessor_bytes = []
    for index, accessor in enumerate(_entries(label, header, "accessors")):
        what = f"accessor {index}"
        kind, component = accessor.get("type"), accessor.get("componentType")
        if kind not in GLTF_TYPES or component not in GLTF_COMPONENTS:
            raise InputError(
                f"mesh file {label!r}: {what} has type {kind!r} and componentType {component!r}; expected a type "
                f"of {', '.join(GLTF_TYPES)} and a componentType of {', '.join(map(str, GLTF_COMPONENTS))}"
            )
        count = _whole(label, f"{what}'s count", accessor.get("count"))
        name, component_bytes = GLTF_COMPONENTS[component]
        element = component_bytes * GLTF_TYPES[kind]
        nbytes = count * element
        elements = f"{count} {kind} {name} elements of {element} bytes, {_size(nbytes)}"
        if "bufferView" not in accessor:
            if index not in decoded:
                zero_filled += count
                if zero_filled > MAX_ZERO_FILLED_ELEMENTS:
                    hint = f" (install DracoPy to decode {DRACO})" if index in draco else ""
                    so_far = f", {zero_filled} such elements in all" if zero_filled > count else ""
                    raise ResourceError(
                        f"mesh file {label!r}: {what} declares {elements}, with no bufferView: they would be "
                        f"filled with zeros{so_far}; accessors without a bufferView may declare at most "
                        f"{MAX_ZERO_FILLED_ELEMENTS} elements in all{hint}"
                    )
        else:
            view = _whole(label, f"{what}'s bufferView", accessor["bufferView"])
            if view >= len(views):
                raise InputError(f"mesh file {label!r}: {what} refers to bufferView {view}; the file has {len(views)}")
            start = _whole(label, f"{what}'s byteOffset", accessor.get("byteOffset", 0))
            length, stride = views[view]
            if stride is not None and stride < element and count > 1:
                raise InputError(
                    f"mesh file {label!r}: {what}'s elements are {element} bytes, longer than the byteStride "
                    f"{stride} of bufferView {view}"
                )
            need = start + (nbytes if stride is None or count == 0 else (count - 1) * stride + element)
            if need > length:
                spacing = f", {stride} bytes apart" if stride is not None else ""
                raise InputError(
                    f"mesh file {label!r}: {what} declares {elements}{spacing}, from byte {start} of bufferView "
                    f"{view}: it needs {_size(need)} of it, and the bufferView holds {_size(length)}"
                )
        accessor_bytes.append(nbytes)
        declared += nbytes
        if declared > max_bytes:
            raise ResourceError(
                f"mesh file {label!r}: {what} declares {elements}, which brings its accessors to "
                f"{_size(declared)} in all; the limit is {_size(max_bytes)} "
                f"(pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
            )
    _check_primitives(label, header, accessor_bytes, max_bytes)


def _check_primitives(label: str, header: dict, sizes: list, max_bytes: int) -> None:
    """trimesh builds a mesh of its own from every primitive: what they read, summed over them, within the cap.

    Primitives may share accessors (trimesh's own export shares them between
    meshes), so a few thousand primitives of one accessor would otherwise
    copy it a few thousand times.
    """
    used = 0
    for number, mesh in enumerate(_entries(label, header, "meshes")):
        primitives = mesh.get("primitives", [])
        if not isinstance(primitives, list) or not all(isinstance(p, dict) for p in primitives):
            raise InputError(f"mesh file {label!r}: mesh {number}'s primitives must be a list of objects")
        for position, primitive in enumerate(primitives):
            attributes = primitive.get("attributes", {})
            read = list(attributes.values()) if isinstance(attributes, dict) else []
            read += [primitive["indices"]] if "indices" in primitive else []
            for index in dict.fromkeys(read):
                if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(sizes):
                    raise InputError(
                        f"mesh file {label!r}: mesh {number}, primitive {position} refers to accessor {index!r}; "
                        f"the file has {len(sizes)}"
                    )
                used += sizes[index]
            if used > max_bytes:
                raise ResourceError(
                    f"mesh file {label!r}: mesh {number}, primitive {position} brings the accessor bytes its "
                    f"primitives read (each builds a mesh of its own) to {_size(used)} in all; the limit is "
                    f"{_size(max_bytes)} (pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
                )


def _parse(label: str, read, max_bytes: int, resolver=None) -> trimesh.Trimesh:
    """Run the trimesh reader ``read`` and flatten its scene; errors name ``label``.

    When the reader fails after ``resolver`` refused a reference, that refusal is raised instead.
    """
    try:
        scene = read()
    except IbaoError:
        raise
    except Exception as exc:  # trimesh raises many kinds on malformed files
        if resolver is not None and resolver.error is not None:
            raise resolver.error from None
        raise InputError(f"mesh file {label!r} could not be read: {type(exc).__name__}: {exc}") from None
    mesh = _flatten(label, scene, max_bytes)
    if len(mesh.faces) == 0:
        raise InputError(f"mesh file {label!r} holds no triangles")
    return mesh


def _flatten(label: str, scene: trimesh.Scene, max_bytes: int) -> trimesh.Trimesh:
    """Every triangle mesh instance of ``scene``, transformed to world space, as one mesh.

    A scene graph that places its meshes more than once may flatten to at most
    ``max_bytes`` (float64 vertices, int64 faces): a few hundred nodes can
    otherwise make a small file expand a thousandfold.
    """
    instances = []
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry[geometry_name]
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces) > 0:  # not point clouds, paths, empty
            instances.append((transform, geometry_name, geometry))
    if not instances:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    flattened = sum(24 * (len(g.vertices) + len(g.faces)) for _, _, g in instances)
    distinct = {name: g for _, name, g in instances}
    if flattened > max_bytes and len(instances) > len(distinct):
        triangles = sum(len(g.faces) for _, _, g in instances)
        raise ResourceError(
            f"mesh file {label!r}: its scene graph places {len(distinct)} mesh{'es' if len(distinct) > 1 else ''} "
            f"{len(instances)} times, {triangles} triangles that flatten to {_size(flattened)}; the limit is "
            f"{_size(max_bytes)} "
            f"(pass max_bytes= or set {MAX_ARCHIVE_BYTES_VARIABLE})"
        )
    vertices, faces, offset = [], [], 0
    for transform, _, geometry in instances:
        v = np.asarray(geometry.vertices, dtype=np.float64)
        v = v @ transform[:3, :3].T + transform[:3, 3]
        f = np.asarray(geometry.faces, dtype=np.int64)
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    vertices, faces = np.concatenate(vertices), np.concatenate(faces)
    return trimesh.Trimesh(vertices, _clean_faces(vertices, faces), process=False)


def _clean_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Drop faces that use a non-finite vertex or repeat a vertex index."""
    finite = np.isfinite(vertices).all(axis=1)[faces].all(axis=1)
    distinct = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return faces[finite & distinct]
