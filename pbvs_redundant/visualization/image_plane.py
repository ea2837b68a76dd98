"""The image plane: true and estimated feature trajectories f_i(t) inside the image border.

A feature is f = lambda / d [x, y] [m] on the sensor (``PinholeCamera.project``); the
figure shows it in millimetres by default, with the sensor's border when the camera has
an ``image_size`` and the data's bounding box otherwise.
"""

from __future__ import annotations

import numpy as np

from ..camera import PinholeCamera
from ..exceptions import StateError

__all__ = ["plot_feature_trajectories", "plot_image_plane"]

#: Units the figure can use, with their factor from metres.
UNITS = {"m": 1.0, "mm": 1e3, "um": 1e6}


def _features(array, name: str) -> np.ndarray:
    f = np.asarray(array, dtype=float)
    if f.ndim != 3 or f.shape[2] != 2 or f.shape[0] == 0:
        raise StateError(f"{name} must have shape (N, k, 2) with N >= 1, got {f.shape}")
    return f


def plot_feature_trajectories(
    features,
    features_est=None,
    image_size=None,
    *,
    ax=None,
    unit: str = "mm",
    title: str | None = None,
):
    """Draw feature trajectories (N, k, 2) [m] in the image plane; returns the Figure.

    Args:
        features: True features f_i(t) (N, k, 2) [m], solid lines.
        features_est: Estimated features (N, k, 2) [m], dashed lines in the same colour.
        image_size: Sensor (width, height) [m] centred on the optical axis; ``None`` draws
            the bounding box of the data instead, labelled as such.
        ax: Matplotlib axes to draw into; default a new Figure (no pyplot state).
        unit: ``"m"``, ``"mm"`` or ``"um"`` for the axes.
        title: Axes title.

    Start points are circles, end points crosses; each feature point keeps one colour.
    """
    if unit not in UNITS:
        raise StateError(f"unit must be one of {sorted(UNITS)}, got {unit!r}")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    scale = UNITS[unit]
    f = _features(features, "features") * scale
    fe = None if features_est is None else _features(features_est, "features_est") * scale
    if fe is not None and fe.shape[1:] != f.shape[1:]:
        raise StateError(f"features_est has shape {fe.shape}, features {f.shape}: k must match")
    if ax is None:
        fig = Figure(figsize=(6.0, 5.0), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure

    k = f.shape[1]
    colors = [f"C{i % 10}" for i in range(k)]
    for i in range(k):
        c = colors[i]
        ax.plot(f[:, i, 0], f[:, i, 1], "-", color=c, lw=1.6)
        if fe is not None:
            ax.plot(fe[:, i, 0], fe[:, i, 1], "--", color=c, lw=1.2, alpha=0.85)
        ax.plot(f[0, i, 0], f[0, i, 1], "o", color=c, ms=7, mfc="white", mew=1.6)
        ax.plot(f[-1, i, 0], f[-1, i, 1], "x", color=c, ms=8, mew=2.0)
        ax.annotate(
            str(i), f[-1, i], textcoords="offset points", xytext=(5, 5), color=c, fontsize=8
        )

    data = f.reshape(-1, 2) if fe is None else np.vstack([f.reshape(-1, 2), fe.reshape(-1, 2)])
    data = data[np.all(np.isfinite(data), axis=1)]
    if image_size is not None:
        w, h = np.asarray(image_size, dtype=float).reshape(2) * scale
        lo, hi = np.array([-w / 2, -h / 2]), np.array([w / 2, h / 2])
        border_label, style = "image border", dict(ec="black", lw=1.5, ls="-")
    else:
        lo, hi = data.min(axis=0), data.max(axis=0)
        pad = 0.05 * max(float(np.max(hi - lo)), 1e-12)
        lo, hi = lo - pad, hi + pad
        border_label, style = "data extent (no image size)", dict(ec="0.5", lw=1.0, ls=":")
    ax.add_patch(Rectangle(tuple(lo), *(hi - lo), fill=False, **style))
    view_lo = np.minimum(lo, data.min(axis=0)) if len(data) else lo
    view_hi = np.maximum(hi, data.max(axis=0)) if len(data) else hi
    margin = 0.06 * float(np.max(view_hi - view_lo))
    ax.set_xlim(view_lo[0] - margin, view_hi[0] + margin)
    ax.set_ylim(view_lo[1] - margin, view_hi[1] + margin)
    ax.plot([0.0], [0.0], "+", color="0.6", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel(f"image x [{unit}]")
    ax.set_ylabel(f"image y [{unit}]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)

    handles = [Line2D([], [], color="0.2", ls="-", label="true")]
    if fe is not None:
        handles.append(Line2D([], [], color="0.2", ls="--", label="estimated"))
    handles += [
        Line2D([], [], color="0.2", ls="", marker="o", mfc="white", label="start"),
        Line2D([], [], color="0.2", ls="", marker="x", mew=2.0, label="end"),
        Line2D([], [], color=style["ec"], ls=style["ls"], lw=style["lw"], label=border_label),
        Line2D([], [], color="0.6", ls="", marker="+", ms=10, label="optical axis"),
    ]
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.9)
    return fig


def plot_image_plane(
    result,
    camera: PinholeCamera | None = None,
    *,
    estimate: bool = True,
    ax=None,
    unit: str = "mm",
    title: str | None = None,
):
    """The image-plane figure of a run: ``result.features`` (and ``features_est``).

    Args:
        result: A ``Result`` (or mapping) with ``features`` (N, k, 2) and optionally
            ``features_est`` [m].
        camera: Gives the image border through ``image_size``; ``None`` or a camera
            without an image size draws the data extent instead.
        estimate: Also draw the estimated features.
        ax, unit, title: As for ``plot_feature_trajectories``.
    """
    try:
        features = result["features"]
    except KeyError:
        raise StateError("the result has no 'features' array to draw") from None
    features_est = None
    if estimate:
        try:
            features_est = result["features_est"]
        except KeyError:
            features_est = None
    image_size = None if camera is None else camera.image_size
    return plot_feature_trajectories(
        features, features_est, image_size, ax=ax, unit=unit, title=title
    )
