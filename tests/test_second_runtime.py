"""A second OpenCL implementation: Intel's CPU runtime from the ``intel`` extra.

- the wheel's library is found and registered with the ICD loader (fake
  environments: everywhere);
- where the runtime is installed (CI installs it): every method gives PoCL's
  bits, with normals given and reconstructed, and the kernel-against-twin
  tests pass with it as the device (in a subprocess: the device is chosen
  per process).  Elsewhere these skip with the reason.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ibao_cl
import twin_scenes
from ibao_cl import methods, runtime
from ibao_cl.errors import NoDeviceError

TESTS = Path(__file__).parent
INSTALL = 'pip install ".[intel]"'


def _intel():
    try:
        return ibao_cl.Runtime("intel")
    except NoDeviceError as exc:
        pytest.skip(f"Intel's OpenCL CPU runtime is not installed ({INSTALL}): {str(exc).splitlines()[0]}")


def _wheel(prefix: Path, icd_names: str | None) -> Path:
    (prefix / "lib").mkdir(parents=True)
    library = prefix / "lib" / runtime.INTEL_WHEEL_LIBRARY
    library.write_bytes(b"")
    if icd_names is not None:
        vendors = prefix / "etc" / "OpenCL" / "vendors"
        vendors.mkdir(parents=True)
        (vendors / "intel-cpu.icd").write_text(icd_names + "\n")
    return library


def test_a_wheel_whose_icd_names_a_missing_path_is_registered(tmp_path):
    library = _wheel(tmp_path, "/opt/anaconda1anaconda2anaconda3/lib/libintelocl.so")
    assert runtime.wheel_icd_libraries(str(tmp_path)) == [str(library)]


def test_a_wheel_whose_icd_works_is_left_to_the_loader(tmp_path):
    library = _wheel(tmp_path, "placeholder")
    (tmp_path / "etc" / "OpenCL" / "vendors" / "intel-cpu.icd").write_text(f"{library}\n")
    assert runtime.wheel_icd_libraries(str(tmp_path)) == []
    assert runtime.wheel_icd_libraries(str(tmp_path / "elsewhere")) == []


def test_the_users_own_icd_filenames_are_kept(monkeypatch, tmp_path):
    library = _wheel(tmp_path, None)
    monkeypatch.setattr(runtime.sys, "prefix", str(tmp_path))
    environ = {}
    runtime.register_wheel_icds(environ)
    assert environ == {"OCL_ICD_FILENAMES": str(library)}
    environ = {"OCL_ICD_FILENAMES": "/my/libOpenCL-impl.so"}
    runtime.register_wheel_icds(environ)
    assert environ == {"OCL_ICD_FILENAMES": "/my/libOpenCL-impl.so"}


def test_intel_is_listed_and_chosen_by_name_but_not_by_default(monkeypatch):
    intel = _intel()
    assert "intel" in intel.info.label.lower()
    assert any("intel" in d.label.lower() for d in ibao_cl.devices())
    monkeypatch.delenv("IBAO_CL_DEVICE", raising=False)
    default = runtime.find_device(None)
    if default.type & 4:  # a GPU is everyone's default
        return
    assert default.platform.name.strip() == "Portable Computing Language"  # no GPU: PoCL, not the second CPU runtime
    monkeypatch.setenv("IBAO_CL_DEVICE", "intel")
    assert "intel" in runtime.find_device(None).platform.name.lower()


@pytest.mark.parametrize("name", list(methods.METHODS))
def test_every_method_gives_pocls_bits(name):
    intel, pocl = _intel(), ibao_cl.Runtime("pocl")
    camera = ibao_cl.Camera.from_fov(53, 29, 60.0)  # partial work-groups and lane vectors
    depth, normals = twin_scenes.bumpy(camera).float32()
    method = methods.method(name)
    for given in (normals, None):
        on_intel = method.run(depth, camera, given, radius=0.7, samples=16, device=intel)
        on_pocl = method.run(depth, camera, given, radius=0.7, samples=16, device=pocl)
        assert np.array_equal(on_intel, on_pocl), f"{name}: {np.count_nonzero(on_intel != on_pocl)} pixels differ"


def test_the_twins_pass_on_intel():
    _intel()
    files = ["test_twins.py", "test_hbao.py", "test_gtao.py", "test_vbao.py", "test_ssrt.py"]
    env = {**os.environ, "IBAO_CL_DEVICE": "intel"}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "twin",
                           *(str(TESTS / f) for f in files)], cwd=TESTS, env=env, capture_output=True, text=True,
                          timeout=1800)
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-2000:]
    assert done.returncode == 0, f"twin tests on Intel's runtime: {summary}\n{done.stdout[-4000:]}"
    assert " passed" in summary and "failed" not in summary, summary
