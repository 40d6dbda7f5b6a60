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

from .camera import Camera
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


def run(enqueue: Enqueue, params, depth, camera: Camera, normals=None, *, device=None, tag: str) -> np.ndarray:
    """A method's public call: upload the view, enqueue the method's passes, download the AO.

    ``tag`` names the call's pooled output buffer (``"<tag>:out"``).
    """
    frame = upload_frame(depth, camera, normals, device=device)
    rt = frame.runtime
    out = rt.buffer(f"{tag}:out", frame.shape.padded_pixels * 4)
    events = enqueue(frame, params, out)
    return rt.download_image(out, frame.shape, wait_for=events[-1:])
