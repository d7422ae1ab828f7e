"""The figure style of docs/results: one look for every figure the analysis draws.

- widths of one column (3.5 in) or two columns (7 in); no font below 8 pt;
- the Okabe–Ito palette (distinguishable with every common colour-vision deficiency), one fixed
  colour and marker per method in every figure;
- method names as the paper writes them, planning stages in words;
- units on every axis: a label ends with its unit in parentheses, e.g. ``NT (s)``.

``apply()`` sets matplotlib's rcParams; the helpers below name, colour and tag what a figure
draws. A drawn series carries the method it shows as its ``gid`` (``tag``), and a method the
figure cannot show gets a legend entry saying why (``absent``): the figure tests count both.
"""

from __future__ import annotations

from collections.abc import Iterable

import matplotlib as mpl
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

ONE_COLUMN = 3.5  # in
TWO_COLUMNS = 7.0  # in
FONT_SIZE = 8.0  # pt: the smallest font of any figure
DPI = 200  # of the saved PNGs (a 7 in figure is 1400 px wide)

OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
}
"""Okabe & Ito (2008), "Color Universal Design"."""

GREY = "#7f7f7f"  # targets, references and other non-data marks
TARGET = "#333333"  # the target 1 − α

METHOD_ORDER = ("icp", "aicp", "offcp", "acp_a", "acp_w", "nominal", "orca")
METHOD_NAMES = {
    "icp": "ICP",
    "aicp": "AICP",
    "offcp": "OffCP",
    "acp_a": "ACP-A",
    "acp_w": "ACP-W",
    "nominal": "Nominal",
    "orca": "ORCA",
}
METHOD_COLORS = {
    "icp": OKABE_ITO["blue"],
    "aicp": OKABE_ITO["sky_blue"],
    "offcp": OKABE_ITO["vermillion"],
    "acp_a": OKABE_ITO["bluish_green"],
    "acp_w": OKABE_ITO["reddish_purple"],
    "nominal": OKABE_ITO["orange"],
    "orca": OKABE_ITO["black"],
}
METHOD_MARKERS = {
    "icp": "o",
    "aicp": "P",
    "offcp": "s",
    "acp_a": "^",
    "acp_w": "v",
    "nominal": "X",
    "orca": "D",
}

STAGE_NAMES = {
    "predict": "prediction from the real history",
    "simulate": "calibration rollouts",
    "predict_calibration": "prediction of the calibration windows",
    "quantile": "conformal quantiles",
    "mpc": "MPC solves",
    "orca": "ORCA robot step",
}
"""Planning stages of ``steps.parquet`` (``time_<stage>``) in words."""
STAGE_COLORS = {  # Paul Tol's "light" scheme: pale, told apart from the methods' colours
    "predict": "#EEDD88",
    "simulate": "#77AADD",
    "predict_calibration": "#EE8866",
    "quantile": "#44BB99",
    "mpc": "#BBBBBB",
    "orca": "#FFAABB",
}

METRIC_LABELS = {
    "sr": "SR (fraction of cases)",
    "cr": "CR (fraction of pairs)",
    "cr_after_start": "CR without frame 0 (fraction of pairs)",
    "nt": "NT (s)",
    "pl": "PL (m)",
    "itr": "ITR (fraction of frames)",
    "sd": "SD (m)",
}
"""Axis label of each metric, with its unit (SPEC §8)."""
BETTER = {
    "sr": "max",
    "cr": "max",
    "cr_after_start": "max",
    "nt": "min",
    "pl": "min",
    "itr": "min",
    "sd": "max",
}


def apply() -> None:
    """Set matplotlib's rcParams to the style (call before creating a figure)."""
    mpl.rcParams.update(
        {
            "font.size": FONT_SIZE,
            "axes.titlesize": FONT_SIZE + 1,
            "axes.labelsize": FONT_SIZE,
            "xtick.labelsize": FONT_SIZE,
            "ytick.labelsize": FONT_SIZE,
            "legend.fontsize": FONT_SIZE,
            "legend.title_fontsize": FONT_SIZE,
            "figure.titlesize": FONT_SIZE + 2,
            "figure.labelsize": FONT_SIZE,
            "axes.prop_cycle": mpl.cycler(color=[METHOD_COLORS[m] for m in METHOD_ORDER]),
            "axes.spines.top": False,
            "axes.spines.right": False,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "grid.linewidth": 0.5,
            "axes.linewidth": 0.6,
            "xtick.major.width": 0.6,
            "ytick.major.width": 0.6,
            "lines.linewidth": 1.2,
            "lines.markersize": 4,
            "legend.frameon": False,
            "legend.handlelength": 1.6,
            "figure.dpi": 100,
            "savefig.dpi": DPI,
            "figure.constrained_layout.use": True,
            "pdf.fonttype": 42,
        }
    )


def figure(width: float = TWO_COLUMNS, height: float = 2.6, **subplots):
    """``plt.subplots`` at ``width`` (ONE_COLUMN or TWO_COLUMNS) by ``height`` inches with the
    style applied and a constrained layout; returns (fig, axes) as ``plt.subplots`` does."""
    import matplotlib.pyplot as plt

    if width not in (ONE_COLUMN, TWO_COLUMNS):
        raise ValueError(f"figure width {width} in: use ONE_COLUMN or TWO_COLUMNS")
    apply()
    return plt.subplots(figsize=(width, height), layout="constrained", **subplots)


def method_of(value: object) -> str:
    """The method key of a method name or key (``"ACP-W"`` or ``"acp_w"`` -> ``"acp_w"``)."""
    text = str(value)
    for key, name in METHOD_NAMES.items():
        if text in (key, name):
            return key
    return text


def name(method: object) -> str:
    """The method as the paper writes it (unknown methods as given)."""
    return METHOD_NAMES.get(str(method), str(method))


def color(method: object) -> str:
    return METHOD_COLORS.get(str(method), GREY)


def marker(method: object) -> str:
    return METHOD_MARKERS.get(str(method), "o")


def ordered(methods: Iterable[object]) -> list[str]:
    """Distinct methods in the paper's order (ICP first, ORCA last), unknown ones after."""
    seen = list(dict.fromkeys(str(m) for m in methods if pd.notna(m)))
    rank = {m: k for k, m in enumerate(METHOD_ORDER)}
    return sorted(seen, key=lambda m: (rank.get(m, len(rank)), m))


def tag(artist, method: object):
    """Mark ``artist`` as data of ``method`` (its gid; every part of a container such as bars);
    returns the artist."""
    from matplotlib.container import Container

    if isinstance(artist, Container):
        for part in artist.get_children():
            part.set_gid(f"method={method}")
    else:
        artist.set_gid(f"method={method}")
    return artist


def method_handle(method: object, label: str | None = None, **line) -> Line2D:
    """A legend handle in the method's colour and marker, tagged with the method."""
    style = dict(color=color(method), marker=marker(method), lw=1.2, ms=4)
    style.update(line)
    handle = Line2D([], [], label=label or name(method), **style)
    return tag(handle, method)


def patch_handle(label: str, color: str = GREY, alpha: float = 0.3) -> Rectangle:
    """A filled-square legend handle (a band, a shaded side, a bar stage)."""
    return Rectangle((0, 0), 1, 1, color=color, alpha=alpha, label=label)


def absent(method: object, why: str) -> Line2D:
    """A legend entry stating that ``method`` (present in the runs) is not drawn, and why."""
    handle = Line2D([], [], ls="none", marker="", label=f"{name(method)}: {why}")
    handle.set_gid(f"absent={method}")
    return handle


def legend(where, handles, **kwargs):
    """``where.legend(handles=handles, **kwargs)`` (a figure or an axes) that keeps the methods
    its handles show and state absent (the handle copies a legend draws lose their gids)."""
    gids = [h.get_gid() or "" for h in handles]
    made = where.legend(handles=handles, **kwargs)
    made.set_gid(";".join(g for g in gids if g))
    return made


def methods_drawn(fig) -> tuple[set[str], set[str]]:
    """(methods with a tagged artist or legend entry in ``fig``, methods a legend of ``fig``
    states absent)."""
    drawn, missing = set(), set()
    gids = [part for artist in fig.findobj() for part in (artist.get_gid() or "").split(";")]
    for gid in gids:  # a legend made by ``legend`` holds its handles' gids, ";"-separated
        if gid.startswith("method="):
            drawn.add(gid.removeprefix("method="))
        elif gid.startswith("absent="):
            missing.add(gid.removeprefix("absent="))
    return drawn, missing


def panel_letter(ax, letter: str) -> None:
    """A bold panel letter at the top left, outside the axes."""
    ax.set_title(letter, loc="left", fontweight="bold", fontsize=FONT_SIZE + 1)
