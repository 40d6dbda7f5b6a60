"""Test setup: PoCL's kernel cache in a temporary folder, the PoCL device by name, a runtime fixture."""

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
