"""The OpenCL runtime: devices by name, clear errors without a platform, build logs on failure."""

import numpy as np
import pyopencl as cl
import pytest

import ibao_cl
from ibao_cl import runtime


def test_devices_lists_pocl():
    found = ibao_cl.devices()
    assert any("portable computing language" in d.platform.lower() for d in found)
    for d in found:
        assert d.type in ("CPU", "GPU", "ACCELERATOR", "OTHER") and d.compute_units >= 1


@pytest.mark.parametrize("name", ["pocl", "PoCL", "Portable Computing Language", "pthread"])
def test_device_by_name_substring(name):
    rt = ibao_cl.Runtime(name)
    assert "portable computing language" in rt.info.platform.lower()
    assert rt.is_cpu and rt.lanes in (1, 4, 8, 16)


def test_unknown_device_lists_the_available_ones():
    with pytest.raises(ibao_cl.NoDeviceError, match=r"No OpenCL device matches 'no-such-gpu'.*Available: .*Portable"):
        ibao_cl.Runtime("no-such-gpu")


def test_environment_variable_picks_the_device(monkeypatch):
    monkeypatch.setenv("IBAO_CL_DEVICE", "no-such-gpu")
    with pytest.raises(ibao_cl.NoDeviceError, match="no-such-gpu"):
        runtime.find_device()
    monkeypatch.setenv("IBAO_CL_DEVICE", "pthread")
    assert "pthread" in runtime.find_device().name


def test_device_argument_accepts_a_runtime_and_a_device():
    rt = ibao_cl.Runtime("pocl")
    depth = np.full((8, 8), 2.0, np.float32)
    camera = ibao_cl.Camera.from_fov(8, 8, 60.0)
    a = ibao_cl.ibao(depth, camera, device=rt)
    b = ibao_cl.ibao(depth, camera, device=rt.device)
    assert np.array_equal(a, b)
    assert runtime.get_runtime(rt) is rt
    with pytest.raises(TypeError, match="device must be"):
        ibao_cl.ibao(depth, camera, device=3)


def test_no_platform_says_how_to_get_one(monkeypatch):
    def no_platforms():
        raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    monkeypatch.setattr(cl, "get_platforms", no_platforms)
    with pytest.raises(ibao_cl.NoDeviceError, match=r'pip install "ibao_cl\[pocl\]"'):
        ibao_cl.ibao(np.ones((4, 4)), ibao_cl.Camera.from_fov(4, 4, 60.0), device="pocl")
    monkeypatch.setattr(cl, "get_platforms", lambda: [])
    with pytest.raises(ibao_cl.NoDeviceError, match="No OpenCL platform"):
        ibao_cl.devices()


def test_build_failure_shows_the_compiler_log():
    rt = runtime.get_runtime("pocl")
    with pytest.raises(ibao_cl.KernelBuildError) as info:
        rt.program("ibao.cl", {"LANES": 3, "NS": 4})
    message = str(info.value)
    assert "ibao.cl" in message and "-DLANES=3" in message
    assert "LANES must be 1, 4, 8 or 16" in message  # the #error line, from the build log


def test_programs_are_built_once_per_option_set():
    rt = runtime.get_runtime("pocl")
    first = rt.program("normals.cl", {"LANES": 1})
    assert rt.program("normals.cl", {"LANES": 1}) is first
    assert rt.program("normals.cl", {"LANES": 4}) is not first


def test_kernel_sources_ship_with_the_package():
    source = runtime.kernel_source("ibao.cl")
    assert '#include "common.h"' not in source and "oct_decode" in source


def test_buffers_are_reused_while_their_size_stays():
    rt = runtime.get_runtime("pocl")
    a = rt.buffer("test:reuse", 1024)
    assert rt.buffer("test:reuse", 1024) is a
    assert rt.buffer("test:reuse", 2048) is not a


def test_images_beyond_the_device_buffer_limit_are_refused_with_the_figures():
    rt = ibao_cl.Runtime("pocl")
    side = int(np.sqrt(rt.max_buffer_bytes / runtime.WIDEST_TEXEL_BYTES)) + 64
    with pytest.raises(ibao_cl.ResourceError, match=rf"image of {side}x{side} pixels needs .* MiB.* at most .* MiB"):
        rt.launch_shape(side, side)
    with pytest.raises(ibao_cl.ResourceError, match=r"buffer 'test:huge' needs"):
        rt.buffer("test:huge", rt.max_buffer_bytes + 1)
    assert rt.launch_shape(side // 2, side // 2).width == side // 2  # a quarter of the limit is served


def test_library_call_above_the_limit_raises_a_resource_error(monkeypatch):
    rt = ibao_cl.Runtime("pocl")
    monkeypatch.setattr(rt, "max_buffer_bytes", 64 * 64 * runtime.WIDEST_TEXEL_BYTES)
    depth = np.full((65, 128), 2.0, np.float32)
    camera = ibao_cl.Camera.from_fov(128, 65, fov_y_deg=60)
    with pytest.raises(ibao_cl.ResourceError, match="image of 128x65 pixels"):
        ibao_cl.ibao(depth, camera, device=rt)
    assert isinstance(ibao_cl.ResourceError("x"), ValueError)


# ---- devices whose compiler fails ---------------------------------------------------------------
# PoCL 3.0's LLVM 14 names an AMD Zen 5 'generic' and refuses to build anything for it; a PoCL built
# with a newer LLVM beside it builds.  Stand-in devices carry what find_device reads.

class _Platform:
    def __init__(self, name, version):
        self.name, self.version = name, version


class _Device:
    def __init__(self, platform, name, kind=cl.device_type.CPU):
        self.platform, self.name, self.type = platform, name, kind
        self.max_compute_units, self.max_clock_frequency = 2, 2600
        self.global_mem_size, self.local_mem_size, self.driver_version = 1 << 30, 1 << 15, "1"


POCL = "Portable Computing Language"
OLD_POCL = _Device(_Platform(POCL, "OpenCL 3.0 PoCL 3.0-rc2"), "pthread-AMD EPYC")
NEW_POCL = _Device(_Platform(POCL, "OpenCL 3.0 PoCL 3.1+debian"), "pthread-skylake-avx512-AMD EPYC")
INTEL = _Device(_Platform("Intel(R) OpenCL", "OpenCL 3.0"), "AMD EPYC")
UNKNOWN_CPU = "error: unknown target CPU 'generic'"


@pytest.fixture
def stand_ins(monkeypatch):
    """find_device over the stand-ins, with the compiler problems the test sets in the returned dict."""
    problems = {}
    monkeypatch.setattr(runtime, "_all_devices", lambda: [INTEL, OLD_POCL, NEW_POCL])
    monkeypatch.setattr(runtime, "compiler_problem", lambda d: problems.get(d.name))
    return problems


def test_the_first_device_that_builds_is_chosen(stand_ins, monkeypatch):
    monkeypatch.delenv("IBAO_CL_DEVICE", raising=False)
    assert runtime.find_device() is OLD_POCL  # every compiler builds: PoCL, the older platform version first
    stand_ins[OLD_POCL.name] = UNKNOWN_CPU
    assert runtime.find_device() is NEW_POCL
    assert runtime.find_device("pocl") is NEW_POCL
    assert runtime.find_device("pthread") is NEW_POCL
    stand_ins[NEW_POCL.name] = UNKNOWN_CPU
    assert runtime.find_device() is INTEL  # no PoCL builds: another CPU runtime that does
    assert runtime.find_device("pocl") is OLD_POCL  # none of the request builds: the first, whose builds say why
    stand_ins[INTEL.name] = "error: no compiler"
    assert runtime.find_device() is OLD_POCL


def test_a_request_for_only_the_failing_device_gets_it(stand_ins):
    stand_ins[OLD_POCL.name] = UNKNOWN_CPU
    assert runtime.find_device("pthread-AMD EPYC") is OLD_POCL


def test_the_probe_reports_the_compilers_error_line(monkeypatch):
    monkeypatch.setattr(runtime, "_probes", {})
    device = runtime.find_device("pocl")
    assert runtime.compiler_problem(device) is None  # the tests' own device builds
    monkeypatch.setattr(runtime, "_probes", {})
    monkeypatch.setattr(runtime, "PROBE_SOURCE", "__kernel void broken(__global float *x) { x[0] = ; }")
    problem = runtime.compiler_problem(device)
    assert problem is not None and "error" in problem.lower()
    listed = runtime.compiler_problems()
    assert listed[runtime._info(device).label] == problem


def test_an_unknown_cpu_gets_a_hint_that_names_the_fix():
    hint = runtime.build_hint(f"Build on <device>:\n\n{UNKNOWN_CPU}\nDevice failed to build the program")
    assert "pocl-opencl-icd" in hint and "IBAO_CL_DEVICE" in hint
    assert runtime.build_hint("error: use of undeclared identifier 'x'") == ""


def test_check_compiler_names_the_device_and_the_fix(stand_ins):
    runtime.check_compiler(NEW_POCL)  # it builds: no error
    stand_ins[OLD_POCL.name] = UNKNOWN_CPU
    with pytest.raises(ibao_cl.KernelBuildError, match=r"Portable Computing Language / pthread-AMD EPYC builds nothing"
                                                        r".*unknown target CPU.*pocl-opencl-icd"):
        runtime.check_compiler(OLD_POCL)
    stand_ins[INTEL.name] = "error: no compiler"
    with pytest.raises(ibao_cl.KernelBuildError, match="no compiler.*choose another device"):
        runtime.check_compiler(INTEL)
