"""Test setup: PoCL's kernel cache in a temporary folder, the PoCL device by name (checked once), a runtime
fixture."""

import os
import tempfile

import pytest

# Before pyopencl loads PoCL: compiled kernels go to a throw-away folder, and
# the tests run on PoCL's CPU device unless IBAO_CL_DEVICE names another.
os.environ.setdefault("POCL_CACHE_DIR", tempfile.mkdtemp(prefix="ibao-cl-pocl-cache-"))
os.environ.setdefault("IBAO_CL_DEVICE", "Portable Computing Language")


@pytest.fixture(scope="module")
def rt():
    """One PoCL runtime per test module."""
    import ibao_cl  # after the environment above

    return ibao_cl.Runtime("pocl")


def pytest_sessionstart(session):
    """Stop at once, with what to install, if the tests' device has no OpenCL or a compiler that builds
    nothing (PoCL 3.0's LLVM 14 on an AMD Zen 5): every test would fail alike."""
    import ibao_cl
    from ibao_cl import runtime

    try:
        runtime.check_compiler(runtime.find_device())
    except (ibao_cl.KernelBuildError, ibao_cl.NoDeviceError) as exc:
        pytest.exit(str(exc), returncode=pytest.ExitCode.USAGE_ERROR)
