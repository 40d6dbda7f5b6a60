"""Image I/O: round trips, channel selection, every error, atomic writes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import OpenImageIO as oiio
import pytest

from ibao_cl import io as ibio
from ibao_cl.errors import InputError, InputTypeError


@pytest.fixture
def depth():
    """A 5 x 7 depth map with a hole (+inf) and values that are not round in binary."""
    values = np.linspace(0.3, 41.7, 35, dtype=np.float32).reshape(5, 7)
    values[2, 3] = np.inf
    return values


@pytest.fixture
def ao():
    return np.linspace(0.0, 1.0, 6 * 9, dtype=np.float32).reshape(6, 9) ** 1.3


def write_oiio(path, pixels, names, fmt=oiio.FLOAT):
    """Write an (H, W, C) array with the given channel names straight through OpenImageIO."""
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], fmt)
    spec.channelnames = names
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.ascontiguousarray(pixels))
    out.close()


def leftovers(folder):
    return sorted(name for name in os.listdir(folder) if ".tmp" in name)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("ext", [".exr", ".tif", ".pfm", ".npy"])
def test_float_round_trip_is_exact(tmp_path, depth, ext):
    path = tmp_path / f"depth{ext}"
    ibio.write_image(path, depth)
    back = ibio.read_depth(path)
    assert back.dtype == np.float32 and back.shape == depth.shape
    np.testing.assert_array_equal(back, depth)


@pytest.mark.parametrize("order", ["<f4", ">f4"])
def test_pfm_rows_run_bottom_to_top(tmp_path, order):
    image = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], dtype=np.float32)  # row 0 is the top
    scale = b"-1.0" if order == "<f4" else b"1.0"
    path = tmp_path / "hand.pfm"
    path.write_bytes(b"Pf\n3 2\n" + scale + b"\n" + image[::-1].astype(order).tobytes())
    np.testing.assert_array_equal(ibio.read_depth(path), image)
    ibio.write_image(tmp_path / "ours.pfm", image)
    assert (tmp_path / "ours.pfm").read_bytes() == b"Pf\n3 2\n-1.0\n" + image[::-1].astype("<f4").tobytes()


def test_pfm_colour_channels(tmp_path):
    rgb = np.random.default_rng(1).random((3, 4, 3)).astype(np.float32)
    path = tmp_path / "rgb.pfm"
    ibio.write_image(path, rgb)
    np.testing.assert_array_equal(ibio.read_depth(path, channel="G"), rgb[..., 1])
    with pytest.raises(InputError, match=r"rgb\.pfm.*1 or 3 channels, got 2"):
        ibio.write_image(path, rgb[..., :2])


def test_exr_half(tmp_path, ao):
    path = tmp_path / "ao.exr"
    ibio.write_image(path, ao, bits=16)
    np.testing.assert_allclose(ibio.read_depth(path), ao, atol=1e-3)


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("ext", [".png", ".tif"])
def test_integer_round_trip_quantises(tmp_path, ao, ext, bits):
    path = tmp_path / f"ao{ext}"
    ibio.write_image(path, ao, bits=bits)
    step = 1.0 / ((1 << bits) - 1)
    back = ibio.read_depth(path, scale=step)  # integer data: one step = 1/(2^bits − 1)
    np.testing.assert_allclose(back, ao, atol=step / 2 + 1e-7)


def test_png_defaults_to_8_bits_and_clips(tmp_path):
    path = tmp_path / "ao.png"
    ibio.write_image(path, np.array([[-0.5, 0.0, 0.5, 1.0, 7.0, np.nan]]))
    image = oiio.ImageInput.open(str(path))
    assert image.spec().format == oiio.TypeDesc("uint8")
    stored = image.read_image(0, 0, 0, 1, "unknown")[..., 0]
    image.close()
    np.testing.assert_array_equal(stored, [[0, 0, 128, 255, 255, 0]])


def test_sixteen_bit_png_depth_with_scale(tmp_path):
    millimetres = np.array([[0, 1, 1000], [65535, 1234, 42]], dtype=np.uint16)
    path = tmp_path / "sensor.png"
    write_oiio(path, millimetres[..., None], ("Y",), oiio.UINT16)
    depth = ibio.read_depth(path, scale=0.001)
    np.testing.assert_allclose(depth, millimetres * 0.001, rtol=1e-7)
    assert depth[0, 0] == 0  # zero stays zero: "no surface"


def test_rgb_contact_sheet(tmp_path):
    sheet = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    path = tmp_path / "sheet.exr"
    ibio.write_image(path, sheet)
    for index, name in enumerate("RGB"):
        np.testing.assert_array_equal(ibio.read_depth(path, channel=name), sheet[..., index])


def test_hdr_reads_as_float(tmp_path):
    pixels = np.full((3, 4, 3), 0.75, dtype=np.float32)
    path = tmp_path / "depth.hdr"
    write_oiio(path, pixels, ("R", "G", "B"))
    np.testing.assert_allclose(ibio.read_depth(path), 0.75, rtol=1e-2)


# --------------------------------------------------------------------------- channels


def test_channel_selection(tmp_path, depth):
    stack = np.stack([np.full_like(depth, 1), np.full_like(depth, 2), depth, np.full_like(depth, 4)], axis=-1)
    path = tmp_path / "layers.exr"
    write_oiio(path, stack, ("R", "G", "Z", "A"))
    np.testing.assert_array_equal(ibio.read_depth(path), depth)  # the depth-named channel by default
    np.testing.assert_array_equal(ibio.read_depth(path, channel="G"), 2)
    np.testing.assert_array_equal(ibio.read_depth(path, channel="z"), depth)  # case-insensitive
    np.testing.assert_array_equal(ibio.read_depth(path, channel=0), 1)  # index as OIIO lists them
    np.testing.assert_array_equal(ibio.read_depth(path, channel="Z", scale=2.0), depth * 2)


def test_layered_depth_name_and_first_channel_default(tmp_path, depth):
    layered = tmp_path / "layered.exr"
    write_oiio(layered, np.stack([depth + 1, depth], -1), ("view.R", "view.depth"))
    np.testing.assert_array_equal(ibio.read_depth(layered), depth)
    plain = tmp_path / "plain.exr"
    write_oiio(plain, np.stack([depth, depth + 1], -1), ("R", "G"))
    np.testing.assert_array_equal(ibio.read_depth(plain), depth)


def test_npy_channels(tmp_path, depth):
    path = tmp_path / "stack.npy"
    np.save(path, np.stack([depth, depth + 1], -1))
    np.testing.assert_array_equal(ibio.read_depth(path, channel=1), depth + 1)
    np.testing.assert_array_equal(ibio.read_depth(path), depth)


# --------------------------------------------------------------------------- errors


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="absent.exr"):
        ibio.read_depth(tmp_path / "absent.exr")


def test_unknown_channel_lists_the_channels(tmp_path, depth):
    path = tmp_path / "rgb.exr"
    write_oiio(path, np.stack([depth] * 3, -1), ("R", "G", "B"))
    with pytest.raises(InputError, match=r"rgb\.exr.*no channel 'Z' \(channel=\).*R, G, B"):
        ibio.read_depth(path, channel="Z")
    with pytest.raises(InputError, match="no channel 5"):
        ibio.read_depth(path, channel=5)
    for wrong in (1.0, True, ["R"]):
        with pytest.raises(InputTypeError, match=r"channel must be a channel name \(str\) or index \(int\)"):
            ibio.read_depth(path, channel=wrong)
    single = tmp_path / "single.npy"
    np.save(single, depth)
    with pytest.raises(InputError, match=r"single\.npy' has one channel; channel='G' does not exist"):
        ibio.read_depth(single, channel="G")


def test_integer_data_needs_a_scale(tmp_path):
    path = tmp_path / "raw.png"
    write_oiio(path, np.ones((2, 2, 1), np.uint16), ("Y",), oiio.UINT16)
    with pytest.raises(InputError, match=r"raw\.png.*integer.*pass scale="):
        ibio.read_depth(path)
    npy = tmp_path / "raw.npy"
    np.save(npy, np.ones((2, 2), np.uint16))
    with pytest.raises(InputError, match=r"raw\.npy.*integer.*scale"):
        ibio.read_depth(npy)
    for wrong in (-1.0, 0, float("inf"), float("nan")):
        with pytest.raises(InputError, match="scale must be a finite number > 0") as error:
            ibio.read_depth(path, scale=wrong)
        assert not isinstance(error.value, TypeError)
    for wrong in ("2", True, [1.0]):
        with pytest.raises(InputTypeError, match="scale must be a number"):
            ibio.read_depth(path, scale=wrong)
    np.testing.assert_array_equal(ibio.read_depth(path, scale=np.float32(0.5)), 0.5)  # any real number


def test_unsupported_or_unreadable_files(tmp_path):
    cases = []
    other = tmp_path / "depth.jpg2"
    other.write_bytes(b"x")
    cases.append((other, r"depth\.jpg2': unsupported extension '\.jpg2'; expected one of \.exr"))
    broken = tmp_path / "broken.exr"
    broken.write_bytes(b"not an exr at all")
    cases.append((broken, r"broken\.exr' could not be read"))
    truncated = tmp_path / "short.pfm"
    truncated.write_bytes(b"Pf\n4 4\n-1.0\n" + bytes(12))
    cases.append((truncated, r"short\.pfm' could not be read: malformed or truncated"))
    no_header = tmp_path / "text.pfm"
    no_header.write_bytes(b"hello")
    cases.append((no_header, r"text\.pfm' could not be read: not a PFM header"))
    cube = tmp_path / "cube.npy"
    np.save(cube, np.zeros((2, 2, 2, 2)))
    cases.append((cube, r"cube\.npy' holds an array of shape \(2, 2, 2, 2\); expected \(H, W\) or \(H, W, C\)"))
    words = tmp_path / "words.npy"
    np.save(words, np.array([["a", "b"]]))
    cases.append((words, r"words\.npy' holds <U1 data; expected float or integer depth"))
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"\x93NUMPY garbage")
    cases.append((garbage, r"garbage\.npy' could not be read as \.npy"))
    for path, pattern in cases:
        with pytest.raises(InputError, match=pattern) as error:
            ibio.read_depth(path)
        assert repr(str(path)) in str(error.value)  # the message names the file
    with pytest.raises(InputTypeError, match=r"depth file must be a path \(str or os\.PathLike\), got int"):
        ibio.read_depth(3)


def test_write_errors(tmp_path, ao):
    with pytest.raises(InputError, match=r"ao\.jpg': unsupported extension '\.jpg'; expected one of \.exr"):
        ibio.write_image(tmp_path / "ao.jpg", ao)
    with pytest.raises(InputError, match=r"ao\.png': bits=12 is not available for \.png; choose from None, 8, 16"):
        ibio.write_image(tmp_path / "ao.png", ao, bits=12)
    with pytest.raises(InputError, match=r"must have shape \(H, W\) or \(H, W, C\) with C in 1\.\.4, got \(2, 2, 7\)"):
        ibio.write_image(tmp_path / "ao.png", np.zeros((2, 2, 7)))
    with pytest.raises(InputTypeError, match=r"image for .*ao\.exr' must hold real numbers, got dtype <U1"):
        ibio.write_image(tmp_path / "ao.exr", np.array([["a"]]))
    with pytest.raises(InputTypeError, match="image file must be a path"):
        ibio.write_image(None, ao)
    assert leftovers(tmp_path) == []


def test_missing_output_folder_is_named(tmp_path, ao):
    folder = tmp_path / "missing_folder"
    with pytest.raises(InputError, match=r"the folder '.*missing_folder' does not exist") as error:
        ibio.write_image(folder / "ao.exr", ao)
    assert not isinstance(error.value, OSError) and repr(str(folder)) in str(error.value)
    plain = tmp_path / "plain.txt"
    plain.write_text("a file, not a folder")
    with pytest.raises(InputError, match=r"the folder '.*plain\.txt' is not a folder"):
        ibio.write_image(plain / "ao.png", ao)
    assert sorted(os.listdir(tmp_path)) == ["plain.txt"]  # nothing made, no folder created
    with pytest.raises(InputError, match="does not exist"):  # atomic_write itself, which the command line uses
        with ibio.atomic_write(folder / "figures.json"):
            pass


# --------------------------------------------------------------------------- atomicity


@pytest.mark.parametrize("ext", [".exr", ".png", ".npy"])
def test_failed_write_leaves_the_existing_file_untouched(tmp_path, ao, ext, monkeypatch):
    path = tmp_path / f"ao{ext}"
    ibio.write_image(path, ao)
    before = path.read_bytes()

    with pytest.raises(InputError):
        ibio.write_image(path, np.zeros((3, 3, 9)))  # wrong shape: refused before any file is made

    def crash_midway(filename, *args, **kwargs):
        with open(filename, "wb") as handle:
            handle.write(b"half an image")
        raise OSError("disk full")

    monkeypatch.setattr(ibio, "_write_oiio", crash_midway)
    monkeypatch.setattr(ibio.np, "save", lambda handle, *a: crash_midway(handle.name))
    with pytest.raises(OSError, match="disk full"):
        ibio.write_image(path, ao * 0.5)
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_interrupted_write_removes_the_temporary_file(tmp_path, ao, monkeypatch):
    path = tmp_path / "ao.exr"

    def interrupted(filename, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ibio, "_write_oiio", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ibio.write_image(path, ao)
    assert not path.exists() and leftovers(tmp_path) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write into read-only folders")
def test_read_only_folder(tmp_path, ao):
    path = tmp_path / "ao.png"
    ibio.write_image(path, ao)
    before = path.read_bytes()
    tmp_path.chmod(0o555)
    try:
        with pytest.raises(OSError, match=r"ao\.png"):
            ibio.write_image(path, ao * 0.5)
    finally:
        tmp_path.chmod(0o755)
    assert path.read_bytes() == before and leftovers(tmp_path) == []


def test_overwrite_replaces_and_keeps_permissions(tmp_path, ao):
    path = tmp_path / "ao.exr"
    ibio.write_image(path, ao)
    path.chmod(0o640)
    ibio.write_image(path, ao * 0.5)
    np.testing.assert_array_equal(ibio.read_depth(path), ao * 0.5)
    assert path.stat().st_mode & 0o777 == 0o640
    assert leftovers(tmp_path) == []


def test_written_into_a_directory_path_fails_cleanly(tmp_path, ao):
    target = tmp_path / "taken.exr"
    target.mkdir()
    with pytest.raises(OSError, match=r"taken\.exr"):
        ibio.write_image(target, ao)
    assert target.is_dir() and leftovers(tmp_path) == []


# --------------------------------------------------------------------------- signals and stale temporary files

# A child that writes a 2048 x 2048 float PFM (16 MiB) to argv[1] and stops with the whole image in its
# temporary file, before the rename: the parent then signals it mid-write.
SLOW_WRITER = """
import sys, time
import numpy as np
from ibao_cl import io as ibio

def write_then_wait(filename, pixels):
    real_write_pfm(filename, pixels)
    print("written", flush=True)
    time.sleep(60)

real_write_pfm, ibio._write_pfm = ibio._write_pfm, write_then_wait
ibio.write_image(sys.argv[1], np.full((2048, 2048), 0.25, np.float32))
"""


@pytest.fixture
def slow_writer():
    """Start SLOW_WRITER children, each returned once its temporary file is full; all killed at teardown."""
    children = []

    def start(target):
        child = subprocess.Popen([sys.executable, "-c", SLOW_WRITER, str(target)], stdout=subprocess.PIPE, text=True)
        children.append(child)
        assert child.stdout.readline() == "written\n"
        return child

    yield start
    for child in children:
        child.kill()
        child.wait()
        child.stdout.close()


@pytest.fixture
def overwriting(tmp_path, ao, slow_writer):
    """``(target, its bytes, child)``: ``ao`` written to ``tmp_path/ao.pfm``, then a SLOW_WRITER child stopped
    mid-way through overwriting it."""
    target = tmp_path / "ao.pfm"
    ibio.write_image(target, ao)
    before = target.read_bytes()
    return target, before, slow_writer(target)


def dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def temporary_name(target, pid, host=None, token="0badcafe"):
    return f".{target.name}.{host or ibio._host_tag()}-{pid}.{token}.tmp{target.suffix}"


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_sigterm_mid_write_removes_the_temporary_and_keeps_the_old_file(tmp_path, ao, overwriting):
    target, before, child = overwriting
    full = len(b"Pf\n2048 2048\n-1.0\n") + 4 * 2048 * 2048
    assert [os.path.getsize(tmp_path / name) for name in leftovers(tmp_path)] == [full]  # mid-write
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=30) == -signal.SIGTERM  # ended by the signal, as without the handler
    assert leftovers(tmp_path) == []
    assert target.read_bytes() == before


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_what_sigkill_leaves_is_removed_by_the_next_write(tmp_path, ao, overwriting):
    target, before, child = overwriting
    child.kill()
    child.wait(timeout=30)
    assert len(leftovers(tmp_path)) == 1 and target.read_bytes() == before  # SIGKILL cannot be handled
    ibio.write_image(target, ao * 0.5)
    assert leftovers(tmp_path) == []
    np.testing.assert_array_equal(ibio.read_depth(target), ao * 0.5)


def test_stale_temporaries_are_removed_and_nothing_else(tmp_path, ao):
    target = tmp_path / "ao.exr"
    two_days_ago = time.time() - 2 * 24 * 3600
    stale = [temporary_name(target, dead_pid()), ".ao.exr.1a2b3c4d.tmp.exr", temporary_name(target, 4242, "abcdef")]
    for name in stale:
        (tmp_path / name).write_bytes(b"left by a dead writer")
    for name in stale[1:]:  # the old naming and another host's pid: known stale by age only
        os.utime(tmp_path / name, (two_days_ago, two_days_ago))
    user_file = tmp_path / "mine.exr"
    user_file.write_bytes(b"the user's")
    kept = [
        temporary_name(target, os.getpid()),  # a live writer (this process)
        temporary_name(target, dead_pid(), "abcdef"),  # another host, recent: its pid means nothing here
        ".ao.exr.5e6f7a8b.tmp.exr",  # old naming, recent
        temporary_name(tmp_path / "other.exr", dead_pid()),  # another target's
        temporary_name(target, dead_pid()) + ".bak",  # similar names
        temporary_name(target, dead_pid()).lstrip("."),
        ".ao.exr.notmine.tmp.exr",
        temporary_name(target, dead_pid(), token="0BADCAFE"),
        temporary_name(target, 0),
    ]
    for name in kept:
        (tmp_path / name).write_bytes(b"not ours to delete")
    linked = tmp_path / temporary_name(target, dead_pid(), token="11111111")
    linked.symlink_to(user_file)
    folder = tmp_path / temporary_name(target, dead_pid(), token="22222222")
    folder.mkdir()

    ibio.write_image(target, ao)
    remaining = set(os.listdir(tmp_path))
    assert remaining.isdisjoint(stale)
    assert set(kept) | {linked.name, folder.name, user_file.name, target.name} == remaining
    assert user_file.read_bytes() == b"the user's"


def test_sigterm_handler_is_installed_only_during_a_main_thread_write(tmp_path, ao, monkeypatch):
    seen = {}

    def spy(filename, *args, **kwargs):
        seen[threading.current_thread().name] = signal.getsignal(signal.SIGTERM)
        with open(filename, "wb") as handle:
            handle.write(b"image")

    monkeypatch.setattr(ibio, "_write_oiio", spy)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    ibio.write_image(tmp_path / "main.exr", ao)
    worker = threading.Thread(target=ibio.write_image, args=(tmp_path / "worker.exr", ao), name="worker")
    worker.start()
    worker.join()
    assert seen == {"MainThread": ibio._on_sigterm, "worker": signal.SIG_DFL}
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL

    def own_handler(signum, frame):  # an application's own handler is left in place
        pass

    previous = signal.signal(signal.SIGTERM, own_handler)
    try:
        ibio.write_image(tmp_path / "own.exr", ao)
        assert seen["MainThread"] is own_handler and signal.getsignal(signal.SIGTERM) is own_handler
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_text_file_named_npy_is_not_numpy(tmp_path):
    path = tmp_path / "depth.npy"
    path.write_text("1.0 2.0\n3.0 4.0\n")
    with pytest.raises(InputError, match=r"is not a NumPy \.npy file") as info:
        ibio.read_depth(path)
    assert "pickle" not in str(info.value)


def test_an_npy_of_python_objects_is_refused_without_pickle_advice(tmp_path):
    path = tmp_path / "depth.npy"
    np.save(path, np.array([[1.0, "a"]], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="holds Python objects, not numbers") as info:
        ibio.read_depth(path)
    assert "allow_pickle" not in str(info.value)


def test_depth_beyond_float32_is_an_input_error_not_a_warning(tmp_path):
    import warnings

    path = tmp_path / "depth.npy"
    np.save(path, np.array([[1, 2], [3, 4]], np.uint32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning on the way
        with pytest.raises(InputError, match=r"4 values exceed float32's range \(largest 4e\+39 after scale=1e\+39\)"):
            ibio.read_depth(path, scale=1e39)
        assert ibio.read_depth(path, scale=0.5).tolist() == [[0.5, 1.0], [1.5, 2.0]]
