"""Shared figure machinery: file writing, this package's matplotlib settings, margins."""

from __future__ import annotations

import functools
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from hexloc.render import _sink

__all__ = ["fit", "save", "styled"]

# A fixed title height: matplotlib otherwise measures every axis' tick labels at each draw
# to place the title above them, a third of the drawing time of these small panels.
_STYLE = {"axes.titley": 1.02}
#: zlib levels of the files: the same pixels and the same PDF content as matplotlib's
#: default (6) at about 8 % more bytes, and about 10 % less time to write each.
PNG_COMPRESS_LEVEL = 3
PDF_COMPRESS_LEVEL = 1


def styled(func):
    """Run a figure function under this module's matplotlib settings (not global ones)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(_STYLE):
            return func(*args, **kwargs)

    return wrapper


def save(
    fig: plt.Figure, out_dir: str | Path, name: str, *, tight: bool = True, dpi: int = 120
) -> list[Path]:
    """Write ``fig`` as ``name.png`` and ``name.pdf`` into ``out_dir``; close it.

    Both files are rendered into memory first and then written, each atomically
    (:func:`hexloc.render._sink.deliver`): a failure in either leaves neither half-written.
    ``tight=False`` skips the bounding-box pass (one draw less per file) for figures laid
    out with fixed margins (:func:`fit`).
    """
    bbox = "tight" if tight else None
    try:
        png, pdf = io.BytesIO(), io.BytesIO()
        fig.savefig(
            png,
            format="png",
            dpi=dpi,
            bbox_inches=bbox,
            pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL},
        )
        with matplotlib.rc_context({"pdf.compression": PDF_COMPRESS_LEVEL}):
            fig.savefig(pdf, format="pdf", bbox_inches=bbox)
    finally:
        plt.close(fig)
    return _sink.deliver(
        out_dir, [(f"{name}.png", png.getvalue()), (f"{name}.pdf", pdf.getvalue())]
    )


def fit(
    fig: plt.Figure,
    *,
    left: float = 0.75,
    right: float = 0.15,
    top: float = 0.55,
    bottom: float = 0.55,
    wspace: float = 0.6,
    hspace: float = 0.45,
) -> None:
    """Fixed margins in inches (``tight_layout`` costs a full draw per figure)."""
    w, h = fig.get_size_inches()
    ncols = fig.axes[0].get_gridspec().ncols if fig.axes else 1
    nrows = fig.axes[0].get_gridspec().nrows if fig.axes else 1
    aw = (w - left - right - wspace * (ncols - 1)) / ncols
    ah = (h - top - bottom - hspace * (nrows - 1)) / nrows
    fig.subplots_adjust(
        left=left / w,
        right=1 - right / w,
        top=1 - top / h,
        bottom=bottom / h,
        wspace=wspace / aw,
        hspace=hspace / ah,
    )
