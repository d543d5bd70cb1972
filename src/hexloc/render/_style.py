"""Shared figure machinery: file writing, this package's matplotlib settings, margins."""

from __future__ import annotations

import functools
import io
import textwrap
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FormatStrFormatter, NullFormatter, NullLocator

from hexloc.render import _sink

__all__ = ["band", "clipped_titles", "fit", "keep_titles_inside", "log_if_wide", "save", "styled"]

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
        keep_titles_inside(fig)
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


def _titles(fig: plt.Figure) -> list[tuple[object, object]]:
    """(title text, its axes or None for the figure's) of every non-empty title."""
    out: list[tuple[object, object]] = []
    sup = getattr(fig, "_suptitle", None)
    if sup is not None and sup.get_text():
        out.append((sup, None))
    for ax in fig.axes:
        for t in (ax.title, ax._left_title, ax._right_title):
            if t.get_text():
                out.append((t, ax))
    return out


#: Slack of the clipping test, in pixels (anti-aliasing of the glyphs' edges).
_SLACK_PX = 1.0


def clipped_titles(fig: plt.Figure) -> list[str]:
    """The titles (the figure's and each axes') whose drawn extent is not inside the
    figure: the text a reader would see cut at the edge."""
    renderer = fig.canvas.get_renderer()
    w, h = fig.bbox.width, fig.bbox.height
    out = []
    for t, _ in _titles(fig):
        bb = t.get_window_extent(renderer)
        if (
            bb.x0 < -_SLACK_PX
            or bb.y0 < -_SLACK_PX
            or bb.x1 > w + _SLACK_PX
            or bb.y1 > h + _SLACK_PX
        ):
            out.append(t.get_text())
    return out


def keep_titles_inside(fig: plt.Figure, *, margin: float = 0.02) -> None:
    """The layout rule every saved figure passes (:func:`save` applies it): a title wider
    than the figure (less ``margin`` on each side, a fraction of the width) is wrapped
    onto more lines; the figure's own title makes the figure taller by the added lines,
    the axes keeping their size and place from the bottom, so nothing it overlapped
    before overlaps now. An axes title is made smaller first (down to 6 pt), then
    wrapped. Measuring the texts costs no draw of the figure."""
    renderer = fig.canvas.get_renderer()
    room = fig.bbox.width * (1 - 2 * margin)
    for t, ax in _titles(fig):
        bb = t.get_window_extent(renderer)
        if bb.width <= room and bb.x0 >= 0 and bb.x1 <= fig.bbox.width:
            continue
        if ax is not None:
            while t.get_fontsize() > 6 and t.get_window_extent(renderer).width > room:
                t.set_fontsize(t.get_fontsize() - 1)
            bb = t.get_window_extent(renderer)
            if bb.width <= room:
                continue
        text = t.get_text()
        chars = max(10, int(len(text) * room / bb.width))
        while True:
            wrapped = textwrap.fill(text, chars, break_on_hyphens=False)
            t.set_text(wrapped)
            bb = t.get_window_extent(renderer)
            if chars <= 10 or (bb.x0 >= 0 and bb.x1 <= fig.bbox.width and bb.width <= room):
                break
            chars = max(10, int(chars * 0.85))
        if ax is None:
            extra = (wrapped.count("\n") - text.count("\n")) * t.get_fontsize() * 1.3 / 72.0
            if extra > 0:
                w_in, h_in = fig.get_size_inches()
                sp = fig.subplotpars
                top_in, bottom_in = (1 - sp.top) * h_in, sp.bottom * h_in
                fig.set_size_inches(w_in, h_in + extra)
                fig.subplots_adjust(
                    top=1 - (top_in + extra) / (h_in + extra), bottom=bottom_in / (h_in + extra)
                )
                renderer = fig.canvas.get_renderer()
        # a title not centred (or made before the figure grew) is moved inside
        bb = t.get_window_extent(renderer)
        if bb.x0 < 0 or bb.x1 > fig.bbox.width:
            t.set_horizontalalignment("center")
            if ax is None:
                t.set_x(0.5)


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


def band(
    ax: Any, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, colour: Any, *, alpha: float = 0.18
) -> None:
    """Shade the 95 % band ``lo..hi`` over ``x`` where both ends are finite."""
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(x[ok], lo[ok], hi[ok], color=colour, alpha=alpha, lw=0)


def log_if_wide(ax: Any, values: np.ndarray) -> None:
    """A log y axis (plain number labels) when the positive ``values`` span more than 8x."""
    v = values[np.isfinite(values) & (values > 0)]
    if v.size and v.max() / v.min() > 8.0:
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        # Unlabelled minor ticks of a log axis cost a Tick object each at every draw.
        ax.yaxis.set_minor_locator(NullLocator())
