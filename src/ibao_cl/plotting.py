"""matplotlib without a display, one style per method, and figures saved atomically."""

from __future__ import annotations

import functools
import os

#: Markers dealt to the registry's names in order (with tab20's colours: a filtered method and its raw pass
#: are one hue, dark and light).
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "h", "<", ">", "p", "d", "H", "8", "+", "x", "1", "2", "3")


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (PNG files, no screen)."""
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError('plots need matplotlib: pip install "ibao_cl[full]"') from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@functools.lru_cache(maxsize=None)
def _names() -> tuple[str, ...]:
    from .methods import KERNELS, METHODS

    return tuple(METHODS) + tuple(k for k in KERNELS if k not in METHODS)


def style(name: str) -> dict:
    """``color`` and ``marker`` of method or kernel ``name`` in every plot: the same in each panel and
    each figure, distinct for every name of the registry (others: matplotlib's cycle)."""
    names = _names()
    if name not in names:
        return {}
    index = names.index(name)
    return {"color": pyplot().get_cmap("tab20")(index % 20), "marker": MARKERS[index % len(MARKERS)]}


def save_figure(fig, path: str | os.PathLike, **options) -> None:
    """Save a figure as PNG through a temporary file (an existing file survives a failure), then close it."""
    from .io import atomic_write

    try:
        with atomic_write(path) as temporary:
            fig.savefig(temporary, format="png", dpi=100, **options)
    finally:
        pyplot().close(fig)
