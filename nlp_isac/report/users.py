"""The secrecy rate against the number K of users: one panel per objective (sum, min), one
curve per scheme (matplotlib, no pyplot state).

Input: rows (mappings) with ``objective`` ("sum" or "min"), ``users`` (K >= 1), ``scheme``
(a `nlp_isac.core.schemes.SCHEMES` name) and ``value`` (the verified objective, bps/Hz, or
None where the point was refused, skipped or not verified), as written by
``scripts/users_study.py``. Output: ``(fig, axes)``, two axes side by side (or stacked below
5 in), K on the x axes, bps/Hz on the y axes, one legend below the panels. A missing point is
a gap in its curve (NaN), never a 0; a verified 0 is drawn at 0. Journal style of
`nlp_isac.report.style`: no titles but the panel labels "(a) ...".
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from nlp_isac.core.schemes import SCHEMES
from nlp_isac.report.style import figure_width, legend_columns, new_figure, styled

__all__ = ["plot_secrecy_vs_users", "secrecy_table"]

#: The panels, in order: objective and its axis label.
PANELS = (("sum", "sum secrecy rate (bps/Hz)"), ("min", "least user's rate (bps/Hz)"))


def secrecy_table(rows: Iterable[Mapping[str, Any]]) -> tuple[np.ndarray, tuple[str, ...],
                                                                dict[str, np.ndarray]]:
    """The rows as arrays: the K values (sorted), the schemes (in `SCHEMES` order) and, per
    objective, a (schemes, K) float array of values, NaN where a value is missing."""
    rows = list(rows)
    ks = np.array(sorted({int(r["users"]) for r in rows}), dtype=int)
    schemes = tuple(s for s in SCHEMES if any(r["scheme"] == s for r in rows))
    out = {}
    for objective, _ in PANELS:
        table = np.full((len(schemes), len(ks)), np.nan)
        for r in rows:
            if r["objective"] == objective and r["value"] is not None:
                table[schemes.index(r["scheme"]), int(np.searchsorted(ks, int(r["users"])))] \
                    = float(r["value"])
        out[objective] = table
    return ks, schemes, out


@styled
def plot_secrecy_vs_users(rows: Iterable[Mapping[str, Any]], *,
                          width: float | str | None = None) -> tuple[Figure, np.ndarray]:
    """Each scheme's verified objective against K, panel (a) the sum objective, (b) the min.

    Parameters
    ----------
    rows : iterable of mapping
        See the module docstring.
    width : "column", "page" or inches, optional
        Print width (default a column: the panels are stacked).

    Returns
    -------
    (Figure, ndarray of two Axes)
    """
    ks, schemes, tables = secrecy_table(rows)
    w = figure_width(width)
    side = w >= 5.0
    fig, axes = new_figure(w, 0.38 * w + 0.7 if side else 1.25 * w, nrows=1 if side else 2,
                           ncols=2 if side else 1, sharex=True)
    axes = np.asarray(axes).ravel()
    for p, (ax, (objective, label)) in enumerate(zip(axes, PANELS, strict=True)):
        table = tables[objective]
        for s, name in enumerate(schemes):
            spec = SCHEMES[name]
            ax.plot(ks, table[s], color=spec.color, marker=spec.marker, ms=4.0 - 0.4 * s,
                    lw=1.0, ls=("-", "--", "-.", ":")[s % 4], mfc=None if s % 2 == 0
                    else "white", zorder=3 + s, label=spec.label)
        ax.set_title(f"({'ab'[p]}) objective {objective}")  # panel label
        ax.set_ylabel(label)
        ax.set_xticks(ks)
        ax.set_xlim(float(ks.min()) - 0.3, float(ks.max()) + 0.3)
        top = np.nanmax(table, initial=0.0)
        ax.set_ylim(-0.03 * max(top, 1.0), 1.08 * top if top > 0 else 1.0)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1:] if not side else axes:
        ax.set_xlabel("number of users K")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center",
               ncols=legend_columns(labels, w, most=3))
    return fig, axes
