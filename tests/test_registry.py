"""One run path per method: the public function and the registry check the same keywords and enqueue the same passes."""

import inspect

import numpy as np
import pytest

import ibao_cl
from ibao_cl import methods, pipeline
from ibao_cl.bilateral import Filtered
from ibao_cl.errors import InputError, InputTypeError

CAMERA = ibao_cl.Camera.from_fov(20, 12, 60.0)
DEPTH = (2.0 + 0.1 * np.arange(20)[None, :] + np.zeros((12, 1))).astype(np.float32)
#: The public function's own arguments, not the method's keywords.
CALL_ARGUMENTS = ("depth", "camera", "normals", "device", "guard")
#: A value other than the default for keywords of every method (each method takes those it has).
OTHER_VALUES = {"radius": 0.7, "samples": 8, "power": 2.0, "tile": 2, "blur_radius": 1, "depth_tolerance": 0.2,
                "max_radius_px": 40.0, "strength": 0.5, "falloff": 0.5, "seed": 7, "intensity": 1.0}


def _function_defaults(method: methods.Method) -> dict:
    return {name: p.default for name, p in inspect.signature(method.function).parameters.items()
            if name not in CALL_ARGUMENTS}


@pytest.mark.parametrize("name", methods.METHODS)
def test_the_public_function_takes_exactly_the_registry_keywords_with_the_checks_defaults(name):
    m = methods.METHODS[name]
    defaults = _function_defaults(m)
    params = m.params({})
    if isinstance(params, Filtered):
        written = {**pipeline.defaults_of(type(params.sampling).check), **pipeline.defaults_of(Filtered.check)}
    else:
        written = pipeline.defaults_of(type(params).check)
    assert set(defaults) == set(written) == set(m.keywords) | set(m.fixed)
    for key, value in written.items():
        assert defaults[key] == value, f"{name}: {key} defaults to {defaults[key]!r} in the function, {value!r} in check"


@pytest.mark.parametrize("name", methods.METHODS)
def test_the_public_function_documents_every_argument_once(name):
    """Every argument of the public function has one numpydoc entry, shared ones filled in (ibao_cl._docs)."""
    function = methods.METHODS[name].function
    doc = inspect.getdoc(function)
    assert "{{" not in doc, f"{name}: an unfilled shared parameter"
    section = doc.split("Parameters\n----------\n", 1)[1].split("\n\nReturns", 1)[0]
    entries = [line.split(" :")[0] for line in section.splitlines() if line and not line.startswith(" ")]
    documented = [n.strip() for entry in entries for n in entry.split(",")]
    assert sorted(documented) == sorted(inspect.signature(function).parameters), name


@pytest.mark.parametrize("name", methods.METHODS)
def test_the_public_function_runs_the_registry_passes_with_the_registry_checks(name, monkeypatch):
    m = methods.METHODS[name]
    keywords = {k: v for k, v in OTHER_VALUES.items() if k in m.keywords}
    seen = []
    real_run = pipeline.run

    def spy(enqueue, params, *args, **kwargs):
        seen.append((enqueue, params))
        return real_run(enqueue, params, *args, **kwargs)

    monkeypatch.setattr(inspect.getmodule(m.function), "run", spy)
    got = m.run(DEPTH, CAMERA, **keywords)
    assert len(seen) == 1
    enqueue, params = seen[0]
    assert enqueue is m.enqueue
    assert params == m.params(keywords)
    # ... and the registry's pipeline on a resident frame gives the call's bits
    frame = ibao_cl.frame.upload_frame(DEPTH, CAMERA)
    out = frame.runtime.buffer("test-registry:out", frame.shape.padded_pixels * 4)
    events = m.pipeline(frame, keywords, out)()
    resident = frame.runtime.download_image(out, frame.shape, wait_for=events[-1:])
    assert np.array_equal(resident.view(np.uint32), got.view(np.uint32))


@pytest.mark.parametrize("name", methods.METHODS)
def test_the_registry_refuses_what_the_public_function_refuses(name):
    m = methods.METHODS[name]
    with pytest.raises(InputTypeError, match="unexpected parameters"):
        m.params({"no_such_keyword": 1})
    with pytest.raises(TypeError):
        m.run(DEPTH, CAMERA, no_such_keyword=1)
    for key in set(m.keywords) & {"samples", "radius", "blur_radius"}:
        with pytest.raises(InputError, match=key):
            m.params({key: -1})
        with pytest.raises(InputError, match=key):
            m.run(DEPTH, CAMERA, **{key: -1})


@pytest.mark.parametrize("name", [n for n, m in methods.METHODS.items() if m.fixed])
def test_a_method_that_fixes_a_keyword_refuses_it(name):
    m = methods.METHODS[name]
    for key, value in m.fixed.items():
        with pytest.raises(InputTypeError, match=f"fixes {key}"):
            m.params({key: value})


@pytest.mark.parametrize("function", [ibao_cl.ssao, ibao_cl.hbao, ibao_cl.gtao, ibao_cl.vbao])
def test_filtered_methods_check_the_filter_with_or_without_it(function):
    """blur=False still checks the filter's keywords (they are the method's keywords either way)."""
    for blur in (True, False):
        with pytest.raises(InputError, match="blur_radius"):
            function(DEPTH, CAMERA, blur=blur, blur_radius=0)
    with pytest.raises(InputTypeError, match="blur must be True or False"):
        function(DEPTH, CAMERA, blur="no")
