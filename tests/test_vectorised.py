"""The PoCL builds stay vectorised: packed float instructions, no out-of-line builtin calls.

Small source edits can silently turn a kernel scalar or make a builtin an
out-of-line call (measured: docs/PERFORMANCE.md), at 5-20x cost.
This reads the machine code PoCL cached for each kernel with ``objdump``.
"""

import os
import re
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump (binutils)")

KERNELS = ("ssao", "bilateral", "ibao", "ibao_surfels", "reconstruct_normals", "pack_normals", "hbao", "gtao", "vbao")
PACKED = re.compile(r"\bv(mul|add|sub|div|sqrt|max|min|cmp\w*)ps\b")
LIBRARY_CALL = re.compile(r"\bcall\s+\S+\s+<_Z\w*>")  # a call into PoCL's builtin library


RUN_KERNELS = """
import numpy as np, ibao_cl
camera = ibao_cl.Camera.from_fov(64, 48, 60.0)
depth = np.random.default_rng(0).uniform(2.0, 5.0, (48, 64)).astype(np.float32)
normals = np.dstack([np.zeros_like(depth), np.zeros_like(depth), np.ones_like(depth)])
assert ibao_cl.get_runtime("pocl").lanes > 1, "PoCL should report a SIMD width"
ibao_cl.ssao(depth, camera, device="pocl")                   # reconstruct_normals, ssao, bilateral
ibao_cl.ibao(depth, camera, normals=normals, device="pocl")  # pack_normals, ibao_surfels, ibao
ibao_cl.hbao(depth, camera, device="pocl")                   # hbao
ibao_cl.gtao(depth, camera, device="pocl")                   # gtao
ibao_cl.vbao(depth, camera, normals=normals, device="pocl")  # vbao
"""


#: IBAO with its 8-byte surfels (the paper's variant's texel), whose gathers are float2 pairs.
RUN_FLOAT_SURFELS = """
import numpy as np, ibao_cl
camera = ibao_cl.Camera.from_fov(64, 48, 60.0)
depth = np.random.default_rng(0).uniform(2.0, 5.0, (48, 64)).astype(np.float32)
normals = np.dstack([np.zeros_like(depth), np.zeros_like(depth), np.ones_like(depth)])
ibao_cl.ibao(depth, camera, normals=normals, device="pocl", surfel_format="float")
"""


def _builds(tmp_path_factory, name: str, script: str):
    """A fresh PoCL kernel cache holding only the vector builds that ``script`` makes."""
    folder = tmp_path_factory.mktemp(name)
    env = {**os.environ, "POCL_CACHE_DIR": str(folder), "IBAO_CL_DEVICE": "pocl"}
    subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=300)
    return folder


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """The default (vector) builds of every kernel."""
    return _builds(tmp_path_factory, "pocl-vector-builds", RUN_KERNELS)


@pytest.fixture(scope="module")
def float_surfel_cache(tmp_path_factory):
    """IBAO's vector builds with 8-byte surfels."""
    return _builds(tmp_path_factory, "pocl-float-surfel-builds", RUN_FLOAT_SURFELS)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_machine_code_is_vectorised(cache, kernel):
    libraries = list(cache.rglob(f"{kernel}.so"))
    assert libraries, f"no compiled {kernel}.so under POCL_CACHE_DIR"
    for library in libraries:
        code = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(library)], capture_output=True,
                              text=True, check=True).stdout
        assert len(PACKED.findall(code)) >= 10, f"{library}: few packed float instructions -- scalar code?"
        calls = LIBRARY_CALL.findall(code)
        assert not calls, f"{library}: builtins compiled as out-of-line calls: {sorted(set(calls))[:5]}"


def _host_flags() -> set:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as info:
            return next((set(line.split(":", 1)[1].split()) for line in info if line.startswith("flags")), set())
    except OSError:
        return set()


#: Kernels whose sampling loops gather per lane, and the vgather forms their default builds use (common.h): on
#: AVX-512 every gather (IBAO's 4-byte packed surfels as vgatherdps); on AVX2 the float2 gathers only, which
#: no default build has since IBAO's surfels are 4 bytes (4-byte vgatherdps measured slower there).
AVX512 = "avx512f" in _host_flags()
GATHERING = ({"ssao": ("vgatherdps",), "ibao": ("vgatherdps",), "hbao": ("vgatherdps",), "gtao": ("vgatherdps",),
              "vbao": ("vgatherdps",)} if AVX512 else {})
#: The lane counts whose builds gather in hardware: 16 on AVX-512 hosts, 8 and 16 on AVX2 hosts.
HARDWARE_GATHER_LANES = (16,) if AVX512 else (8, 16) if "avx2" in _host_flags() else ()


@pytest.mark.skipif(not HARDWARE_GATHER_LANES, reason="hardware gathers are built on AVX-512 and AVX2 hosts only")
@pytest.mark.parametrize("kernel", sorted(GATHERING))
def test_vector_builds_gather_in_hardware(cache, kernel):
    """On AVX-512 (16 lanes) and AVX2 (8 and 16 lanes), common.h's GATHER_* are vgather instructions, not
    per-lane extracts, loads and inserts."""
    import ibao_cl

    lanes = ibao_cl.get_runtime("pocl").kernel_lanes(kernel)
    if lanes not in HARDWARE_GATHER_LANES:
        pytest.skip(f"{kernel} runs {lanes} lanes on this device, which gather lane by lane")
    for library in cache.rglob(f"{kernel}.so"):
        code = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(library)], capture_output=True,
                              text=True, check=True).stdout
        for instruction in GATHERING[kernel]:
            assert re.search(rf"\b{instruction}\b", code), f"{library}: no {instruction}"


@pytest.mark.skipif(not HARDWARE_GATHER_LANES, reason="hardware gathers are built on AVX-512 and AVX2 hosts only")
def test_8_byte_surfels_gather_pairs_in_hardware(float_surfel_cache):
    """IBAO with 8-byte surfels gathers each sample's (depth, area) pair as one double: vgatherdpd, on AVX-512
    and on AVX2 (GATHER_PAIR)."""
    import ibao_cl

    lanes = ibao_cl.get_runtime("pocl").kernel_lanes("ibao")
    if lanes not in HARDWARE_GATHER_LANES:
        pytest.skip(f"ibao runs {lanes} lanes on this device, which gather lane by lane")
    libraries = list(float_surfel_cache.rglob("ibao.so"))
    assert libraries, "no compiled ibao.so"
    for library in libraries:
        code = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(library)], capture_output=True,
                              text=True, check=True).stdout
        assert re.search(r"\bvgatherdpd\b", code), f"{library}: no vgatherdpd"
