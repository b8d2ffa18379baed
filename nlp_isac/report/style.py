"""The journal style every figure shares: IEEE print widths, 8-pt text, TrueType fonts.

`figure_width` turns ``"column"`` (3.5 in), ``"page"`` (7.16 in) or inches into inches;
`styled` draws a function's figure under `STYLE`; `new_figure` makes a constrained-layout
`matplotlib.figure.Figure` (no pyplot state).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import matplotlib
from matplotlib.figure import Figure

from nlp_isac.core.errors import ScenarioError

__all__ = ["STYLE", "WIDTHS_IN", "figure_width", "legend_columns", "new_figure", "styled"]

#: Print widths, inches: an IEEE column and page (two columns).
WIDTHS_IN: dict[str, float] = {"column": 3.5, "page": 7.16}
#: matplotlib settings of every figure and file: 8-pt text at print size, thin lines, and
#: TrueType (Type 42) fonts in PDF/PS instead of Type 3.
STYLE: dict[str, Any] = {
    "pdf.fonttype": 42, "ps.fonttype": 42,
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 8,
    "ytick.labelsize": 8, "legend.fontsize": 8, "legend.title_fontsize": 8,
    "figure.titlesize": 8, "lines.linewidth": 1.0, "lines.markersize": 3.5,
    "axes.linewidth": 0.6, "grid.linewidth": 0.4, "xtick.major.width": 0.6,
    "ytick.major.width": 0.6, "legend.handlelength": 1.8, "legend.borderpad": 0.3,
    "legend.labelspacing": 0.3, "legend.framealpha": 0.9,
}

_F = TypeVar("_F", bound=Callable[..., Any])


def styled(fn: _F) -> _F:
    """Draw under `STYLE` (text sizes are fixed when an artist is made)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with matplotlib.rc_context(STYLE):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def figure_width(width: float | str | None, default: str = "column") -> float:
    """Figure width in inches from ``"column"``, ``"page"``, a number of inches, or None.

    Raises
    ------
    ScenarioError
        Naming ``--width`` for anything else (or a width outside 1..20 in).
    """
    if width is None:
        width = default
    if isinstance(width, str):
        key = width.strip().lower()
        if key in WIDTHS_IN:
            return WIDTHS_IN[key]
        try:
            width = float(key)
        except ValueError:
            raise ScenarioError("--width", f"is {width!r}",
                                "give column (3.5 in), page (7.16 in) or inches") from None
    value = float(width)
    if not (math.isfinite(value) and 1.0 <= value <= 20.0):
        raise ScenarioError("--width", f"is {value:g} in", "use 1 to 20 inches")
    return value


def new_figure(width: float, height: float, nrows: int = 1, ncols: int = 1,
                **kwargs: Any) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height), layout="constrained")
    fig.get_layout_engine().set(w_pad=0.02, h_pad=0.02)
    ax = fig.subplots(nrows, ncols, squeeze=nrows * ncols == 1, **kwargs)
    return fig, ax


def legend_columns(labels: Sequence[str], width_in: float, most: int = 4) -> int:
    """Columns of a legend of ``labels`` that fits ``width_in`` at 8 pt: about 0.065 in per
    character and 0.45 in for a handle and the gaps (a legend wider than the figure is cut)."""
    longest = max((len(t) for t in labels), default=1)
    per = 0.065 * longest + 0.45
    return max(1, min(len(labels), most, int((width_in - 0.1) // per)))
