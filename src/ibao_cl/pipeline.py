"""One run path for every method: checked parameters, upload, the method's passes, download.

Every method module has a parameters class that follows :class:`Params` and
one ``enqueue_*_method(frame, params, out)`` that enqueues all of the
method's passes.  Its public function checks its keywords into that class
and calls :func:`run`; the registry (:mod:`ibao_cl.methods`), the bench, the
quality figures and :func:`ibao_cl.map_frames` call the same
``enqueue_*_method`` on frames they keep resident.  There is no second copy
of a method's passes, and the keywords a method takes are read off its
parameters class (:func:`keywords_of`), never listed by hand.
"""

from __future__ import annotations

import inspect
from typing import Callable, Protocol

import numpy as np

from .camera import Camera, crop_guard
from .errors import InputError, InputTypeError
from .frame import DeviceFrame, upload_frame

#: ``enqueue(frame, params, out)``: enqueue a method's passes on a resident frame into device buffer ``out``
#: and return their events in order (the last one completes ``out``).
Enqueue = Callable[[DeviceFrame, object, object], list]


class Params(Protocol):
    """What a method's parameters are: a frozen dataclass made by ``check``.

    ``check`` takes the method's keywords, keyword-only, with their defaults
    (the only place the defaults are written), and raises
    :class:`~ibao_cl.errors.InputError` naming the argument on a bad value.
    """

    @classmethod
    def check(cls, **keywords) -> Params: ...


def keywords_of(check: Callable) -> tuple[str, ...]:
    """The keyword-only parameters of ``check`` (a ``Params.check``), in order."""
    return tuple(name for name, p in inspect.signature(check).parameters.items() if p.kind is p.KEYWORD_ONLY)


def defaults_of(check: Callable) -> dict:
    """``{keyword: default}`` of ``check``'s keyword-only parameters."""
    return {name: p.default for name, p in inspect.signature(check).parameters.items() if p.kind is p.KEYWORD_ONLY}


def check_guard(guard, shape: tuple[int, int]) -> tuple[int, int]:
    """``guard=(gy, gx)``: the rows and columns at each edge of an ``(H, W)`` input that are not returned.

    Both non-negative integers with ``2 gy < H`` and ``2 gx < W`` (at least one pixel is returned).
    """
    if isinstance(guard, (str, bytes)) or not hasattr(guard, "__len__") or len(guard) != 2:
        raise InputTypeError(f"guard must be (rows, columns), two non-negative integers, got {guard!r}")
    for name, value, side in (("rows", guard[0], shape[0]), ("columns", guard[1], shape[1])):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise InputTypeError(f"guard {name} must be a non-negative integer, got {value!r}")
        if value < 0 or 2 * value >= side:
            raise InputError(f"guard {name} must be in [0, {(side - 1) // 2}] for an input {side} pixels "
                             f"{'high' if name == 'rows' else 'wide'} (2 x guard < side), got {int(value)}")
    return int(guard[0]), int(guard[1])


def run(enqueue: Enqueue, params, depth, camera: Camera, normals=None, *, device=None, guard=(0, 0),
        tag: str) -> np.ndarray:
    """A method's public call: upload the view, enqueue the method's passes, download the AO.

    ``guard=(gy, gx)``: the outer ``gy`` rows and ``gx`` columns are sampled as
    occluders but not returned (:func:`check_guard`); the result is the inner
    crop of the full image, bit for bit.  ``tag`` names the call's pooled
    output buffer (``"<tag>:out"``).
    """
    frame = upload_frame(depth, camera, normals, device=device)
    guard = check_guard(guard, camera.shape)
    rt = frame.runtime
    out = rt.buffer(f"{tag}:out", frame.shape.padded_pixels * 4)
    events = enqueue(frame, params, out)
    return crop_guard(rt.download_image(out, frame.shape, wait_for=events[-1:]), guard)
