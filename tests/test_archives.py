"""Hostile zip archives and glTF files: each is refused with a clear error, fast and without much memory.

The archives are written byte by byte here (``zip_bytes``), so that a member can
declare any size, CRC or compression method; the glTF files (``glb_bytes``) so
that an accessor, bufferView or buffer can declare any size.  Each is loaded in a fresh Python
process that reports the error, the seconds it took and its peak memory above
what it held before (see ``PROBE``); the memory bound is asserted, the time only
printed (``pytest -s``), as timings on a shared machine are not reliable.
"""

from __future__ import annotations

import base64
import bz2
import importlib.util
import json
import os
import re
import struct
import subprocess
import sys
import zipfile
import zlib

import numpy as np
import pytest
import trimesh

from ibao_cl import meshfile, scenes
from ibao_cl.errors import InputError, ResourceError

MEMORY_BOUND_MB = 100
BOMB_MIB = 256  # the real stream behind the bombs: 256 MiB of zeros, 1.1 MB deflated
STORED, DEFLATED, BZIP2 = 0, 8, 12  # zip compression methods


# --------------------------------------------------------------------------- writing archives


def deflate(data: bytes) -> bytes:
    """Raw deflate, as a zip member holds it."""
    packer = zlib.compressobj(6, zlib.DEFLATED, -15)
    return packer.compress(data) + packer.flush()


def member(name, data=b"", *, stream=None, method=DEFLATED, size=None, crc=None, flags=0):
    """A member for ``zip_bytes``: ``data`` deflated or stored (or ``stream`` as given), and what it declares."""
    if stream is None:
        stream = deflate(data) if method == DEFLATED else data
    return {
        "name": name.encode(),
        "stream": stream,
        "method": method,
        "size": len(data) if size is None else size,
        "crc": zlib.crc32(data) if crc is None else crc,
        "flags": flags,
    }


def zip_bytes(members, *, declared_count=None) -> bytes:
    """A zip archive of ``members`` (see ``member``) that declares what they say they are."""
    body, directory = bytearray(), bytearray()
    for m in members:
        fields = (20, m["flags"], m["method"], 0, 0x21, m["crc"], len(m["stream"]), m["size"], len(m["name"]))
        directory += struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, *fields, 0, 0, 0, 0, 0, len(body))
        directory += m["name"]
        body += struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", *fields, 0) + m["name"] + m["stream"]
    count = len(members) if declared_count is None else declared_count
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, count, count, len(directory), len(body), 0)
    return bytes(body + directory + end)


def box_obj() -> bytes:
    return trimesh.creation.box().export(file_type="obj").encode()


def gltf_members(folder="", **uris):
    """A box as glTF in ``folder``; ``uris`` replaces buffer URIs by index name (``b0=``, ``b1=``)."""
    files = trimesh.creation.box().export(file_type="gltf")
    header = json.loads(files["model.gltf"])
    members = []
    for index, buffer in enumerate(header["buffers"]):
        members.append(member(folder + buffer["uri"], files[buffer["uri"]], method=STORED))
        buffer["uri"] = uris.get(f"b{index}", buffer["uri"])
    return [member(folder + "model.gltf", json.dumps(header).encode()), *members]


@pytest.fixture(scope="module")
def bomb_stream():
    """(deflate stream, its CRC): BOMB_MIB MiB of zero bytes."""
    packer, chunk, crc = zlib.compressobj(1, zlib.DEFLATED, -15), bytes(1 << 20), 0
    parts = []
    for _ in range(BOMB_MIB):
        parts.append(packer.compress(chunk))
        crc = zlib.crc32(chunk, crc)
    parts.append(packer.flush())
    return b"".join(parts), crc


# --------------------------------------------------------------------------- the hostile cases

GIB = 1 << 30
BOMB = BOMB_MIB << 20


def declared_huge(stream, crc):  # the declared size alone is over the 2 GiB cap
    return [member("big.obj", box_obj(), size=3 * GIB)]


def honest_bomb(stream, crc):  # the case: a small zip of a huge member of zeros
    return [member("big.obj", stream=stream, size=BOMB, crc=crc)]


def lying_size(stream, crc):  # declares 4 KiB, its stream holds 256 MiB
    return [member("big.obj", stream=stream, size=4096, crc=crc)]


def lying_size_and_crc(stream, crc):  # as above, with the CRC of the first 4 KiB: zipfile's check passes
    return [member("big.obj", stream=stream, size=4096, crc=zlib.crc32(bytes(4096)))]


def many_members(stream, crc):
    return [member(f"parts/{i:05d}.txt", method=STORED) for i in range(20_000)] + [member("mesh.obj", box_obj())]


def lying_member_count(stream, crc):  # 100,000 members declared as 1: zipfile trusts the directory's size
    return [member(f"{i:06d}", method=STORED) for i in range(100_000)] + [member("mesh.obj", box_obj())]


def nested_archive(stream, crc):  # a zip bomb inside a zip: never opened
    inner = zip_bytes([member("big.obj", stream=stream, size=BOMB, crc=crc)])
    return [member("inner.zip", inner, method=STORED)]


def deep_path(stream, crc):  # a legitimate mesh 2,000 folders down: it loads
    return [member("d/" * 2000 + "mesh.obj", box_obj())]


def absolute_member(stream, crc):
    return [member("/tmp/mesh.obj", box_obj())]


def climbing_member(stream, crc):
    return [member("models/../../mesh.obj", box_obj())]


def windows_climbing_member(stream, crc):
    return [member("..\\..\\mesh.obj", box_obj())]


def gltf_outside_buffer(stream, crc):
    return gltf_members(b0="../secret.bin")


def gltf_absolute_buffer(stream, crc):
    return gltf_members("model/", b0="/etc/passwd")


def gltf_url_buffer(stream, crc):
    return gltf_members(b0="file:///etc/passwd")


def gltf_bomb_buffer(stream, crc):  # the glTF is small, its buffer is the bomb
    members = gltf_members()
    members[1] = member(members[1]["name"].decode(), stream=stream, size=BOMB, crc=crc)
    return members


def bzip2_member(stream, crc):  # bzip2 can expand one 4 KiB read to gigabytes: refused before reading
    data = box_obj()
    return [member("mesh.obj", data, stream=bz2.compress(data), method=BZIP2)]


def encrypted_member(stream, crc):
    return [member("mesh.obj", box_obj(), flags=1)]


# name -> (members, declared member count or None, expected error class, message pattern)
CASES = {
    "declared_huge": (declared_huge, None, "ResourceError", r"'big\.obj' declares 3\.0 GiB.*limit is 2\.0 GiB"),
    "honest_bomb": (honest_bomb, None, "ResourceError", r"'big\.obj' would expand .* to 256\.0 MiB .*100:1"),
    "lying_size": (lying_size, None, "InputError", r"'big\.obj' could not be decompressed: Bad CRC-32"),
    "lying_size_and_crc": (lying_size_and_crc, None, "InputError", r"big\.obj'? (could not be read|holds no)"),
    "many_members": (many_members, None, "ResourceError", r"declares 20001 members; the limit is 10000"),
    "lying_member_count": (lying_member_count, 1, "ResourceError", r"central directory of 5\.\d MiB"),
    "nested_archive": (nested_archive, None, "InputError", r"found none \(archives inside it.*'inner\.zip'"),
    "deep_path": (deep_path, None, "loaded", ""),
    "absolute_member": (absolute_member, None, "InputError", r"member '/tmp/mesh\.obj' lies outside the archive"),
    "climbing_member": (climbing_member, None, "InputError", r"member 'models/\.\./\.\./mesh\.obj' lies outside"),
    "windows_climbing_member": (windows_climbing_member, None, "InputError", r"lies outside the archive"),
    "gltf_outside_buffer": (gltf_outside_buffer, None, "InputError",
                            r"'model\.gltf' references '\.\./secret\.bin', which lies outside the archive"),
    "gltf_absolute_buffer": (gltf_absolute_buffer, None, "InputError", r"references '/etc/passwd', which lies outside"),
    "gltf_url_buffer": (gltf_url_buffer, None, "InputError", r"references 'file:///etc/passwd', a URL"),
    "gltf_bomb_buffer": (gltf_bomb_buffer, None, "ResourceError", r"gltf_buffer_0\.bin' would expand"),
    "bzip2_member": (bzip2_member, None, "InputError", r"compression method 12; expected one of stored, deflate"),
    "encrypted_member": (encrypted_member, None, "InputError", r"mesh\.obj' could not be decompressed.*encrypted"),
}

# Loads one archive in a fresh process; prints what happened, how long it took and the memory it added:
# the peak resident set (VmHWM, reset first where the kernel allows) less the resident set before.
# getrusage's ru_maxrss is kept across exec, so there it would include the parent's size; it is the
# fallback where /proc is missing (macOS), as the growth of the peak.
PROBE = r"""
import json, resource, sys, time
from ibao_cl import scenes
from ibao_cl.errors import InputError, ResourceError

def status_mb(field):
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 2**10

def peak_mb():
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10

try:
    with open("/proc/self/clear_refs", "w") as handle:
        handle.write("5")  # peak := current
except OSError:
    pass
try:
    before, peak = status_mb("VmRSS"), lambda: status_mb("VmHWM")
except OSError:
    before, peak = peak_mb(), peak_mb
start = time.perf_counter()
try:
    scenes.load(sys.argv[1])
    outcome, message = "loaded", ""
except ResourceError as error:
    outcome, message = "ResourceError", str(error)
except InputError as error:
    outcome, message = "InputError", str(error)
except Exception as error:
    outcome, message = type(error).__name__, str(error)
seconds = time.perf_counter() - start
print(json.dumps({"outcome": outcome, "message": message, "seconds": seconds, "extra_mb": peak() - before}))
"""


def probe(path) -> dict:
    """Load ``path`` in a fresh process (no archive limit from the environment): what it reports."""
    env = {k: v for k, v in os.environ.items() if k != scenes.MAX_ARCHIVE_BYTES_VARIABLE}
    done = subprocess.run([sys.executable, "-c", PROBE, str(path)], capture_output=True, text=True, env=env,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_archive_is_refused_fast_and_small(tmp_path, bomb_stream, case):
    build, declared_count, outcome, pattern = CASES[case]
    path = tmp_path / f"{case}.zip"
    path.write_bytes(zip_bytes(build(*bomb_stream), declared_count=declared_count))
    report = probe(path)
    print(f"{case}: {report['outcome']} in {report['seconds']:.3f} s, +{report['extra_mb']:.1f} MB")
    assert report["outcome"] == outcome, report["message"]
    assert re.search(pattern, report["message"]), report["message"]
    assert str(path) in report["message"] or outcome == "loaded"  # the error names the archive
    assert report["extra_mb"] <= MEMORY_BOUND_MB


# --------------------------------------------------------------------------- the cap and what stays allowed


def write(tmp_path, name, members, **options):
    path = tmp_path / name
    path.write_bytes(zip_bytes(members, **options))
    return path


def test_max_bytes_from_the_argument_or_the_environment(tmp_path, monkeypatch):
    data = box_obj()
    path = write(tmp_path, "box.zip", [member("box.obj", data)])
    monkeypatch.delenv(scenes.MAX_ARCHIVE_BYTES_VARIABLE, raising=False)
    assert len(scenes.load(path, max_bytes=len(data)).faces) == 12
    with pytest.raises(ResourceError, match=rf"declares {len(data)} bytes.*the limit is {len(data) - 1} bytes"):
        scenes.load(path, max_bytes=len(data) - 1)
    monkeypatch.setenv(scenes.MAX_ARCHIVE_BYTES_VARIABLE, str(len(data) - 1))
    with pytest.raises(ResourceError, match=scenes.MAX_ARCHIVE_BYTES_VARIABLE):
        scenes.load(path)
    assert len(scenes.load(path, max_bytes=len(data)).faces) == 12  # the argument wins
    monkeypatch.setenv(scenes.MAX_ARCHIVE_BYTES_VARIABLE, "2 GiB")
    with pytest.raises(InputError, match=rf"{scenes.MAX_ARCHIVE_BYTES_VARIABLE} must be a whole number of bytes"):
        scenes.load(path)
    for wrong in (0, -5, 1.5, True, "100"):
        with pytest.raises(InputError, match="max_bytes must be a whole number of bytes"):
            scenes.load(path, max_bytes=wrong)


def test_the_cap_counts_every_member_read(tmp_path):
    members = gltf_members()
    sizes = [m["size"] for m in members]  # the glTF and its two buffers
    path = write(tmp_path, "gltf.zip", members)
    assert len(scenes.load(path, max_bytes=sum(sizes)).faces) == 12
    with pytest.raises(ResourceError, match=r"'gltf_buffer_1\.bin' declares 96 bytes.*read in all"):
        scenes.load(path, max_bytes=sum(sizes) - 1)


def test_a_member_never_yields_more_than_it_declares(tmp_path, bomb_stream):
    stream, crc = bomb_stream
    path = write(tmp_path, "lying.zip", [member("big.obj", stream=stream, size=1000, crc=crc)])
    with zipfile.ZipFile(path) as archive:
        reader = meshfile._ArchiveReader(str(path), archive, 1 << 20)
        with pytest.raises(InputError, match="Bad CRC-32"):
            reader.read("big.obj")  # zipfile stops at the declared 1000 bytes, then checks the CRC
    assert reader.used == 0


def test_references_inside_the_archive_load(tmp_path):
    members = gltf_members("scene/", b0="../shared/first%20buffer.bin", b1="./parts/../second.bin")
    members[1]["name"] = b"shared/first buffer.bin"  # percent-encoded in the glTF, as the format wants
    members[2]["name"] = b"scene/second.bin"
    path = write(tmp_path, "gltf.zip", members)
    assert len(scenes.load(path).faces) == 12


def test_missing_reference_is_named(tmp_path):
    path = write(tmp_path, "gltf.zip", gltf_members(b1="absent.bin"))
    with pytest.raises(InputError, match=r"gltf\.zip.*'model\.gltf' references 'absent\.bin', which the archive"):
        scenes.load(path)


def test_stored_and_lzma_members_load(tmp_path):
    for method in (zipfile.ZIP_STORED, zipfile.ZIP_LZMA):
        path = tmp_path / f"box-{method}.zip"
        with zipfile.ZipFile(path, "w", compression=method) as archive:
            archive.writestr("box.obj", box_obj())
        assert len(scenes.load(path).faces) == 12


def test_zip64_end_record_counts(tmp_path):
    """A zip64 end record overrides the classic one in zipfile: the larger figure is checked."""
    classic = zip_bytes([member("mesh.obj", box_obj())])
    end = classic.rindex(b"PK\x05\x06")
    directory_size, directory_at = struct.unpack_from("<II", classic, end + 12)
    record = struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, 20_001, 20_001, directory_size, directory_at)
    locator = struct.pack("<4sIQI", b"PK\x06\x07", 0, end, 1)
    path = tmp_path / "zip64.zip"
    path.write_bytes(classic[:end] + record + locator + classic[end:])
    assert meshfile._directory_extent(str(path)) == (20_001, directory_size)
    with pytest.raises(ResourceError, match="declares 20001 members"):
        scenes.load(path)


# --------------------------------------------------------------------------- hostile glTF files 
#
# A glTF's accessors declare how many elements they hold; trimesh reads them from their bufferViews, and
# fills those without one with zeros.  The files below are written here: the accessor bomb
# (30 million elements and no data, as .gltf, .glb and a zipped .gltf), layouts that reach past the data
# behind them, too many bytes declared in all, and a scene graph that places one mesh thousands of times.
# Each is probed as the archives above are; the valid files beside them still load.

COUNT = 30_000_000
FLOAT, UINT = 5126, 5125
JSON_CHUNK, BIN_CHUNK = 0x4E4F534A, 0x004E4942


def glb_bytes(header: dict, *chunks) -> bytes:
    """A GLB container: ``header`` as its JSON chunk, then ``chunks`` (bytes: BIN; or (type, bytes))."""
    body = json.dumps(header).encode()
    parts = [(JSON_CHUNK, body + b" " * (-len(body) % 4))]
    for chunk in chunks:
        kind, data = chunk if isinstance(chunk, tuple) else (BIN_CHUNK, chunk)
        parts.append((kind, data + bytes(-len(data) % 4)))
    payload = b"".join(struct.pack("<II", len(data), kind) + data for kind, data in parts)
    return struct.pack("<4sII", b"glTF", 2, 12 + len(payload)) + payload


def bomb_header(**extra) -> dict:
    """The issue's file: a triangle mesh whose accessors declare COUNT vertices (3 COUNT indices) and hold nothing."""
    header = {
        "asset": {"version": "2.0", "generator": "hostile"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"name": "bomb", "mesh": 0}],
        "meshes": [{"name": "bomb", "primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2}]}],
        "accessors": [
            {"componentType": FLOAT, "type": "VEC3", "count": COUNT, "min": [-1, -1, -1], "max": [1, 1, 1]},
            {"componentType": FLOAT, "type": "VEC3", "count": COUNT},
            {"componentType": UINT, "type": "SCALAR", "count": 3 * COUNT},
        ],
        "bufferViews": [], "buffers": [],  # trimesh reads accessors only when there is a bufferViews list
    }
    header.update(extra)
    return header


def one_triangle_header(accessor: dict, view: dict, buffer: dict) -> dict:
    """A triangle mesh of one POSITION accessor (index 0, drawn without indices) with the given layout."""
    return {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"componentType": FLOAT, "type": "VEC3", **accessor}],
        "bufferViews": [{"buffer": 0, **view}], "buffers": [buffer],
    }


TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()  # 36 bytes


def gltf_zero_filled(folder):  # the file, plain
    path = folder / "bomb.gltf"
    path.write_text(json.dumps(bomb_header(), indent=1))
    return path


def glb_zero_filled(folder):  # the same in a GLB, beside a real bufferView
    header = bomb_header(bufferViews=[{"buffer": 0, "byteLength": 36}], buffers=[{"byteLength": 36}])
    path = folder / "bomb.glb"
    path.write_bytes(glb_bytes(header, TRIANGLE))
    return path


def zip_gltf_zero_filled(folder):
    path = folder / "bomb.zip"
    path.write_bytes(zip_bytes([member("model/bomb.gltf", json.dumps(bomb_header()).encode())]))
    return path


def glb_accessor_past_view(folder):  # 30 million vertices declared in a 36-byte bufferView
    header = one_triangle_header({"bufferView": 0, "count": COUNT}, {"byteLength": 36}, {"byteLength": 36})
    path = folder / "past_view.glb"
    path.write_bytes(glb_bytes(header, TRIANGLE))
    return path


def glb_view_past_buffer(folder):
    header = one_triangle_header({"bufferView": 0, "count": COUNT}, {"byteLength": 12 * COUNT}, {"byteLength": 36})
    path = folder / "past_buffer.glb"
    path.write_bytes(glb_bytes(header, TRIANGLE))
    return path


def glb_buffer_past_data(folder):  # a buffer that declares 343 MiB, with a 36-byte BIN chunk behind it
    header = one_triangle_header({"bufferView": 0, "count": COUNT}, {"byteLength": 12 * COUNT},
                                 {"byteLength": 12 * COUNT})
    path = folder / "past_data.glb"
    path.write_bytes(glb_bytes(header, TRIANGLE))
    return path


def gltf_buffer_past_file(folder):  # the same with the buffer in a file beside the glTF
    (folder / "triangle.bin").write_bytes(TRIANGLE)
    header = one_triangle_header({"bufferView": 0, "count": COUNT}, {"byteLength": 12 * COUNT},
                                 {"uri": "triangle.bin", "byteLength": 12 * COUNT})
    path = folder / "past_file.gltf"
    path.write_text(json.dumps(header))
    return path


def glb_declared_total(folder):  # 2,100 accessors over one honest 1 MiB bufferView: 2.1 GB declared (and copied)
    header = one_triangle_header({"bufferView": 0, "count": 3}, {"byteLength": 1 << 20}, {"byteLength": 1 << 20})
    spare = {"componentType": FLOAT, "type": "SCALAR", "bufferView": 0, "byteOffset": 4, "count": (1 << 18) - 1}
    header["accessors"] += [spare] * 2100
    path = folder / "declared.glb"
    path.write_bytes(glb_bytes(header, TRIANGLE + bytes((1 << 20) - len(TRIANGLE))))
    return path


def placed(glb: bytes, nodes: int, meshes: int = 1) -> bytes:
    """trimesh's GLB ``glb`` of one mesh, that mesh repeated ``meshes`` times (same accessors), placed by ``nodes``."""
    (length,) = struct.unpack_from("<I", glb, 12)
    header = json.loads(glb[20 : 20 + length])
    header["meshes"] *= meshes
    header["nodes"] = [{"mesh": i % meshes, "translation": [3.0 * i, 0.0, 0.0]} for i in range(nodes)]
    header["scenes"] = [{"nodes": list(range(nodes))}]
    return glb_bytes(header, glb[28 + length :])


def glb_instanced(folder):  # a 20,480-triangle sphere (400 KB) placed by 20,000 nodes: 13.7 GiB flattened
    path = folder / "instanced.glb"
    path.write_bytes(placed(trimesh.creation.icosphere(subdivisions=5).export(file_type="glb"), 20_000))
    return path


def glb_shared_accessors(folder):  # 8,000 meshes of the sphere's accessors: trimesh builds each one
    path = folder / "shared.glb"
    path.write_bytes(placed(trimesh.creation.icosphere(subdivisions=5).export(file_type="glb"), 1, meshes=8_000))
    return path


def box_files():
    return trimesh.creation.box().export(file_type="gltf")


def gltf_box(folder):  # what stays allowed: trimesh's own exports
    for name, data in box_files().items():
        (folder / name).write_bytes(data)
    return folder / "model.gltf"


def gltf_embedded_box(folder):
    path = folder / "embedded.gltf"
    path.write_bytes(trimesh.creation.box().export(file_type="gltf", embed_buffers=True)["model.gltf"])
    return path


def glb_box(folder):
    path = folder / "box.glb"
    path.write_bytes(trimesh.creation.box().export(file_type="glb"))
    return path


def zip_gltf_box(folder):
    path = folder / "box.zip"
    path.write_bytes(zip_bytes([member(f"model/{name}", data) for name, data in box_files().items()]))
    return path


ZERO_FILLED = r"accessor 0 declares 30000000 VEC3 float32 elements of 12 bytes, 343\.3 MiB .*, with no bufferView: " \
              r"they would be filled with zeros; accessors without a bufferView may declare at most 1048576"
# name -> (writer, expected outcome, message pattern)
GLTF_CASES = {
    "gltf_zero_filled": (gltf_zero_filled, "ResourceError", ZERO_FILLED),
    "glb_zero_filled": (glb_zero_filled, "ResourceError", ZERO_FILLED),
    "zip_gltf_zero_filled": (zip_gltf_zero_filled, "ResourceError", r"bomb\.zip!model/bomb\.gltf': " + ZERO_FILLED),
    "glb_accessor_past_view": (glb_accessor_past_view, "InputError",
                               r"accessor 0 declares 30000000 VEC3 float32 elements.*from byte 0 of bufferView 0: "
                               r"it needs 343\.3 MiB \(360000000 bytes\) of it, and the bufferView holds 36 bytes"),
    "glb_view_past_buffer": (glb_view_past_buffer, "InputError",
                             r"bufferView 0 spans bytes 0 to 360000000 of buffer 0, which holds 36 bytes"),
    "glb_buffer_past_data": (glb_buffer_past_data, "InputError",
                             r"buffer 0 declares 343\.3 MiB \(360000000 bytes\), but the file holds 36 bytes for it"),
    "gltf_buffer_past_file": (gltf_buffer_past_file, "InputError",
                              r"buffer 0 declares 343\.3 MiB \(360000000 bytes\), but the file holds 36 bytes"),
    "glb_declared_total": (glb_declared_total, "ResourceError",
                           r"accessor 2049 declares 262143 SCALAR float32 elements of 4 bytes, 1024\.0 KiB "
                           r"\(1048572 bytes\), which brings its accessors to 2\.0 GiB \(2148524064 bytes\) in all; "
                           r"the limit is 2\.0 GiB"),
    "glb_instanced": (glb_instanced, "ResourceError",
                      r"scene graph places 1 mesh 20000 times, 409600000 triangles that flatten to 13\.7 GiB"),
    "glb_shared_accessors": (glb_shared_accessors, "ResourceError",
                             r"mesh 5825, primitive 0 brings the accessor bytes its primitives read \(each builds a "
                             r"mesh of its own\) to 2\.0 GiB \(\d+ bytes\) in all; the limit is 2\.0 GiB"),
    "gltf_box": (gltf_box, "loaded", ""),
    "gltf_embedded_box": (gltf_embedded_box, "loaded", ""),
    "glb_box": (glb_box, "loaded", ""),
    "zip_gltf_box": (zip_gltf_box, "loaded", ""),
}


@pytest.mark.parametrize("case", list(GLTF_CASES))
def test_hostile_gltf_is_refused_fast_and_small(tmp_path, case):
    write_file, outcome, pattern = GLTF_CASES[case]
    path = write_file(tmp_path)
    report = probe(path)
    print(f"{case} ({path.stat().st_size} bytes): {report['outcome']} in {report['seconds']:.3f} s, "
          f"+{report['extra_mb']:.1f} MB")
    assert report["outcome"] == outcome, report["message"]
    assert re.search(pattern, report["message"]), report["message"]
    assert repr(str(path))[:-1] in report["message"] or outcome == "loaded"  # the error names the file
    assert report["extra_mb"] <= MEMORY_BOUND_MB


# --------------------------------------------------------------------------- each glTF check on its own


def write_glb(tmp_path, header, *chunks, name="mesh.glb"):
    path = tmp_path / name
    path.write_bytes(glb_bytes(header, *chunks))
    return path


def triangle_glb(tmp_path, accessor=None, view=None, buffer=None, **header):
    layout = one_triangle_header({"bufferView": 0, "count": 3, **(accessor or {})}, {"byteLength": 36, **(view or {})},
                                 {"byteLength": 36, **(buffer or {})})
    layout.update(header)
    return write_glb(tmp_path, layout, TRIANGLE)


def test_the_triangle_itself_loads(tmp_path):
    mesh = scenes.load(triangle_glb(tmp_path))
    assert len(mesh.faces) == 1 and mesh.area == pytest.approx(0.5)
    assert len(scenes.load(triangle_glb(tmp_path, view={"byteStride": 12})).faces) == 1


def test_interleaved_attributes_fill_their_bufferview_exactly(tmp_path):
    """Positions and normals interleaved 24 bytes apart: the normals end at the view's last byte."""
    normals = np.tile(np.float32([0, 0, 1]), (3, 1))
    data = np.concatenate([np.frombuffer(TRIANGLE, np.float32).reshape(3, 3), normals], axis=1).tobytes()
    header = one_triangle_header({"bufferView": 0, "count": 3}, {"byteLength": 72, "byteStride": 24},
                                 {"byteLength": 72})
    header["accessors"].append({"componentType": FLOAT, "type": "VEC3", "bufferView": 0, "byteOffset": 12, "count": 3})
    header["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 1
    assert scenes.load(write_glb(tmp_path, header, data)).area == pytest.approx(0.5)
    header["accessors"][1]["byteOffset"] = 16
    with pytest.raises(InputError, match=r"accessor 1 .* 24 bytes apart, from byte 16 of bufferView 0: it needs 76"):
        scenes.load(write_glb(tmp_path, header, data))


@pytest.mark.parametrize("accessor,view,buffer,pattern", [
    ({"count": 1.5}, {}, {}, r"accessor 0's count must be a whole number >= 0, got 1\.5"),
    ({"count": "3"}, {}, {}, r"accessor 0's count must be a whole number >= 0, got '3'"),
    ({"count": -3}, {}, {}, r"accessor 0's count must be a whole number >= 0, got -3"),
    ({"count": True}, {}, {}, r"accessor 0's count must be a whole number"),
    ({"componentType": 5124}, {}, {}, r"accessor 0 has type 'VEC3' and componentType 5124; expected a type of SCALAR"),
    ({"type": "VEC5"}, {}, {}, r"accessor 0 has type 'VEC5'"),
    ({"bufferView": 3}, {}, {}, r"accessor 0 refers to bufferView 3; the file has 1"),
    ({"byteOffset": 4}, {}, {}, r"from byte 4 of bufferView 0: it needs 40 bytes of it, and the bufferView holds 36"),
    ({}, {"byteStride": 4}, {}, r"accessor 0's elements are 12 bytes, longer than the byteStride 4 of bufferView 0"),
    ({}, {"byteStride": 16}, {}, r"36 bytes, 16 bytes apart, from byte 0 of bufferView 0: it needs 44 bytes"),
    ({}, {"buffer": 1}, {}, r"bufferView 0 refers to buffer 1; the file has 1"),
    ({}, {"byteOffset": 4}, {}, r"bufferView 0 spans bytes 4 to 40 of buffer 0, which holds 36 bytes"),
    ({}, {"byteLength": -36}, {}, r"bufferView 0's byteLength must be a whole number >= 0, got -36"),
    ({}, {}, {"byteLength": 40}, r"buffer 0 declares 40 bytes, but the file holds 36 bytes for it"),
    ({}, {}, {"byteLength": None}, r"buffer 0's byteLength must be a whole number >= 0, got None"),
])
def test_each_layout_error_is_named(tmp_path, accessor, view, buffer, pattern):
    path = triangle_glb(tmp_path, accessor, view, buffer)
    with pytest.raises(InputError, match=pattern) as error:
        scenes.load(path)
    assert not isinstance(error.value, ResourceError) and repr(str(path)) in str(error.value)


def test_glb_container_errors(tmp_path):
    good = triangle_glb(tmp_path).read_bytes()
    cases = {
        "short.glb": (good[:12], r"not a GLB file"),
        "version.glb": (good[:4] + struct.pack("<I", 1) + good[8:], r"GLB version 1; only glTF 2\.0"),
        "json_chunk.glb": (good[:12] + struct.pack("<I", 1 << 30) + good[16:], r"its JSON chunk declares 1\.0 GiB"),
        "bin_chunk.glb": (good[:-44] + struct.pack("<II", 1 << 30, BIN_CHUNK) + good[-36:],
                          r"a chunk at byte \d+ declares 1\.0 GiB"),
        "no_bin.glb": (good[:-44], r"buffer 0 declares 36 bytes, but the file holds no data for it"),
        "not_json.glb": (good[:20] + b"{" * (len(good) - 64) + good[-44:], r"the GLB's JSON chunk is not glTF JSON"),
    }
    for name, (data, pattern) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match=pattern):
            scenes.load(tmp_path / name)
    (tmp_path / "list.gltf").write_text("[1, 2]")
    with pytest.raises(InputError, match=r"list\.gltf' could not be read: the file is not glTF JSON \(not an object\)"):
        scenes.load(tmp_path / "list.gltf")
    (tmp_path / "deep.gltf").write_text("[" * 100_000)
    with pytest.raises(InputError, match="not glTF JSON"):
        scenes.load(tmp_path / "deep.gltf")


def test_glb_buffers_are_matched_as_trimesh_matches_them(tmp_path):
    """A data: URI buffer first, the BIN chunk second, an unknown chunk skipped: it loads, and the sizes are checked."""
    uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(8)).decode()
    header = one_triangle_header({"bufferView": 0, "count": 3}, {"buffer": 1, "byteLength": 36}, {"byteLength": 36})
    header["buffers"] = [{"uri": uri, "byteLength": 8}, {"byteLength": 36}]
    assert len(scenes.load(write_glb(tmp_path, header, (0x12345678, b"skip"), TRIANGLE)).faces) == 1
    header["buffers"][0]["byteLength"] = 9
    with pytest.raises(InputError, match=r"buffer 0 declares 9 bytes, but the file holds 8 bytes"):
        scenes.load(write_glb(tmp_path, header, TRIANGLE))
    header["buffers"][0]["uri"] = "data:application/octet-stream;base64,AAA"
    with pytest.raises(InputError, match=r"buffer 0's data URI is not valid base64"):
        scenes.load(write_glb(tmp_path, header, TRIANGLE))


def test_gltf_buffer_files_stay_in_their_folder(tmp_path):
    folder = tmp_path / "model"
    folder.mkdir()
    (tmp_path / "secret.bin").write_bytes(TRIANGLE)
    (folder / "a folder.bin").mkdir()
    cases = {
        "../secret.bin": r"references '\.\./secret\.bin', which lies outside its folder",
        "file:///etc/passwd": r"references 'file:///etc/passwd', a URL",
        "absent.bin": r"references 'absent\.bin', which does not exist",
        "a%20folder.bin": r"references 'a%20folder\.bin', which is not a regular file",
    }
    for uri, pattern in cases.items():
        path = folder / "model.gltf"
        path.write_text(json.dumps(one_triangle_header({"bufferView": 0, "count": 3}, {"byteLength": 36},
                                                       {"uri": uri, "byteLength": 36})))
        with pytest.raises(InputError, match=pattern):
            scenes.load(path)
    (folder / "first buffer.bin").write_bytes(TRIANGLE)  # percent-encoded in the glTF, as the format wants
    path.write_text(json.dumps(one_triangle_header({"bufferView": 0, "count": 3}, {"byteLength": 36},
                                                   {"uri": "first%20buffer.bin", "byteLength": 36})))
    assert len(scenes.load(path).faces) == 1


def test_the_cap_counts_what_a_gltf_declares_and_reads(tmp_path, monkeypatch):
    monkeypatch.delenv(scenes.MAX_ARCHIVE_BYTES_VARIABLE, raising=False)
    path = gltf_box(tmp_path)  # accessors: 36 uint32 indices and 8 float32 VEC3 vertices, 240 bytes
    assert len(scenes.load(path, max_bytes=240).faces) == 12
    with pytest.raises(ResourceError, match=r"its buffer files hold 240 bytes in all; the limit is 239 bytes"):
        scenes.load(path, max_bytes=239)
    glb = glb_box(tmp_path)
    assert len(scenes.load(glb, max_bytes=240).faces) == 12
    with pytest.raises(ResourceError, match=r"accessor 1 declares 8 VEC3 float32 elements of 12 bytes, 96 bytes, "
                                            r"which brings its accessors to 240 bytes in all; the limit is 239 bytes"):
        scenes.load(glb, max_bytes=239)
    monkeypatch.setenv(scenes.MAX_ARCHIVE_BYTES_VARIABLE, "239")
    with pytest.raises(ResourceError, match=scenes.MAX_ARCHIVE_BYTES_VARIABLE):
        scenes.load(glb)


def test_small_zero_filled_accessors_pass_and_large_ones_are_counted_together(tmp_path):
    header = json.loads(box_files()["model.gltf"])
    spare = {"componentType": FLOAT, "type": "VEC3", "count": 1 << 19}  # e.g. a sparse accessor, never drawn
    header["accessors"] += [spare]
    path = tmp_path / "model.gltf"
    for name, data in box_files().items():
        if name != "model.gltf":
            (tmp_path / name).write_bytes(data)
    path.write_text(json.dumps(header))
    assert len(scenes.load(path).faces) == 12
    header["accessors"] += [spare, {**spare, "count": 1}]
    path.write_text(json.dumps(header))
    with pytest.raises(ResourceError, match=r"accessor 4 declares 1 VEC3 .* with no bufferView: they would be filled "
                                            r"with zeros, 1048577 such elements in all"):
        scenes.load(path)


@pytest.mark.skipif(importlib.util.find_spec("DracoPy") is not None, reason="DracoPy would decode the accessors")
def test_draco_accessors_without_dracopy_are_zero_filled_and_counted(tmp_path):
    header = bomb_header()
    header["meshes"][0]["primitives"][0]["extensions"] = {
        "KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0, "NORMAL": 1}}}
    header.update(bufferViews=[{"buffer": 0, "byteLength": 36}], buffers=[{"byteLength": 36}])
    with pytest.raises(ResourceError, match=r"accessor 0 declares 30000000 .*\(install DracoPy to decode "
                                            r"KHR_draco_mesh_compression\)"):
        scenes.load(write_glb(tmp_path, header, TRIANGLE))


def test_instances_within_the_cap_load_and_one_large_mesh_is_not_refused(tmp_path):
    three = tmp_path / "three.glb"
    three.write_bytes(placed(trimesh.creation.box().export(file_type="glb"), 3))
    mesh = scenes.load(three, max_bytes=3 * 24 * (8 + 12))  # 1,440 bytes flattened
    assert len(mesh.faces) == 36 and mesh.bounds[1][0] == pytest.approx(6.5)
    with pytest.raises(ResourceError, match=r"places 1 mesh 3 times, 36 triangles that flatten to 1\.4 KiB "
                                            r"\(1440 bytes\); the limit is 1\.4 KiB \(1439 bytes\)"):
        scenes.load(three, max_bytes=3 * 24 * (8 + 12) - 1)
    one = glb_box(tmp_path)  # placed once: flattening only converts it, so the cap does not apply
    assert len(scenes.load(one, max_bytes=240).faces) == 12
    shared = tmp_path / "shared.glb"  # three meshes of one pair of accessors, as trimesh itself exports instances
    shared.write_bytes(placed(trimesh.creation.box().export(file_type="glb"), 3, meshes=3))
    assert len(scenes.load(shared, max_bytes=3 * 240).faces) == 36
    with pytest.raises(ResourceError, match=r"mesh 2, primitive 0 brings the accessor bytes .* to 720 bytes"):
        scenes.load(shared, max_bytes=3 * 240 - 1)
