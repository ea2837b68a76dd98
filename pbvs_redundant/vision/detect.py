"""Find the configured marker in a camera image: its four corners in pixels and in metres.

OpenCV's ArUco detector (``cv2.aruco.ArucoDetector``, which also reads AprilTag families)
finds and identifies the marker; its corners are then refined by fitting a straight line
to each side of the black square and intersecting neighbouring lines.

Why the line fit: measured on rendered images against the ideal projection, OpenCV's
``CORNER_REFINE_SUBPIX`` (``cornerSubPix``) pulls the corners of a black square towards
its inside (-0.13 px on average at 640 x 480, median error 0.21 px), ``CORNER_REFINE_CONTOUR``
is off by 0.7 px, and ``CORNER_REFINE_APRILTAG`` is displaced by a constant +0.35 to +0.46 px
in u and v that depends on its decimation and blur settings. A side of the square is a
straight line in a pinhole image; each edge point is the centroid of the intensity gradient
across the side, which is the edge itself for any symmetric blur (texture filtering, the
pixel footprint), so the intersections carry no such bias: median error 0.005 px, max 0.1 px
over 1200 rendered views at 640 x 480 and 320 x 240; with a third of the light and pixel
noise of 5 grey levels, median 0.07 px and max 0.2 px (``CORNER_REFINE_SUBPIX``: 0.18 and 0.47).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..exceptions import CameraError
from .intrinsics import Intrinsics
from .marker import QUIET_ZONE_CELLS, Marker

__all__ = ["REFINEMENTS", "Detection", "MarkerDetector", "has_quiet_zone", "refine_corners"]

#: Corner refinements: ``"edges"`` (line fit to the sides, the default), ``"subpix"``
#: (OpenCV's ``CORNER_REFINE_SUBPIX``), ``"none"`` (OpenCV's polygon corners).
REFINEMENTS = ("edges", "subpix", "none")

#: Spacing of the intensity samples across a side in the fine search [px].
EDGE_STEP = 0.25
#: Spacing in the coarse search: this fraction of a cell, within bounds [px] (the coarse
#: edge need only fall inside the fine window).
COARSE_STEP_CELLS, COARSE_STEP_MIN, COARSE_STEP_MAX = 0.1, 0.5, 2.0
#: Edge points per side, at most (one per pixel of side below that).
MAX_EDGE_POINTS = 48
#: Coarse search across a side, half-width in cells: the initial corners may be off by most
#: of a cell (a quad cut inside the black square); the edge is the outermost dark-to-light
#: step within it, as the code's own steps lie at least a cell further in.
COARSE_WINDOW_CELLS = 0.8
#: A step counts when its gradient reaches this fraction of the strongest in the window.
STEP_FRACTION = 0.5
#: Fine search around the coarse edge, half-width in cells: the black border and the white
#: quiet zone are each one cell wide, so it sees only the one edge ...
FINE_WINDOW_CELLS = 0.45
#: ... within these bounds [px].
FINE_WINDOW_MIN, FINE_WINDOW_MAX = 1.0, 4.0
#: Passes of the fine search, each re-centred on the last estimate.
FINE_PASSES = 2
#: Edge points closer to a corner than this fraction of the side are not used (near a corner
#: the blur mixes two sides), nor closer than the coarse half-width plus this margin [px].
CORNER_MARGIN_FRACTION, CORNER_MARGIN_PIXELS = 0.08, 1.5
#: Fewest edge points a side needs for its line.
MIN_EDGE_POINTS = 4
#: Edge points further from the first line fit than this [px] (and than three robust
#: standard deviations) are dropped before the second.
OUTLIER_PIXELS = 0.5
#: A refined corner further than this many cells from the initial one is not trusted.
MAX_SHIFT_CELLS = 1.0
#: The quiet-zone test: samples per side, over this span of the side (away from the corners).
QUIET_SAMPLES, QUIET_SAMPLE_SPAN = 9, (0.2, 0.8)
#: Each side's inside/outside difference must reach this fraction of the largest side's ...
QUIET_ZONE_CONTRAST = 0.5
#: ... and this many grey levels (of 255).
MIN_CONTRAST = 20.0


@dataclass(frozen=True)
class Detection:
    """The marker found in one image.

    Attributes:
        found: Whether the configured marker (family and id) was found.
        pixels: Corners (4, 2) [px], OpenCV convention (u right, v down, pixel centres at
            integers), in ``Marker.corners()`` order; NaN when not found.
        features: The same corners as image coordinates (4, 2) [m]
            (``Intrinsics.from_pixels``), what ``PinholeCamera.project`` predicts; NaN when
            not found.
    """

    found: bool
    pixels: np.ndarray
    features: np.ndarray


def _sample(grey: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``grey`` at ``points`` (..., 2) [px] (edge pixels repeated outside)."""
    shape = points.shape[:-1]
    maps = points.reshape(-1, shape[-1] if len(shape) > 1 else 1, 2).astype(np.float32)  # remap takes 2-D maps
    values = cv2.remap(grey, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(shape).astype(float)


def _outward_normals(corners: np.ndarray) -> np.ndarray:
    """Unit normals (4, 2) of the sides i -> i+1 of a quad, pointing away from its centre."""
    along = np.roll(corners, -1, axis=0) - corners
    normals = np.stack([-along[:, 1], along[:, 0]], axis=1) / np.linalg.norm(along, axis=1)[:, None]
    midpoints = corners + 0.5 * along
    flip = np.einsum("ij,ij->i", normals, midpoints - corners.mean(axis=0)) < 0.0
    normals[flip] *= -1.0
    return normals


def _profile_gradient(grey, base, normals, offset, across, rising_only: bool):
    """Intensity gradient (4, n, m - 1) along the outward normals (4, 2) of the sides, at the
    points ``base + (offset + across) normal`` (base (4, n, 2), offset (4, n), across (m,));
    with ``rising_only``, light-to-dark steps count as zero."""
    shift = (offset[:, :, None] + across).astype(np.float32)  # float32: what remap takes
    u = (base[:, :, None, 0] + shift * normals[:, None, None, 0]).astype(np.float32)
    v = (base[:, :, None, 1] + shift * normals[:, None, None, 1]).astype(np.float32)
    m = across.size
    values = cv2.remap(grey, u.reshape(-1, m), v.reshape(-1, m), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gradient = np.diff(values.reshape(u.shape), axis=-1)
    if rising_only:
        np.maximum(gradient, 0.0, out=gradient)
    return gradient


def _edge_points(grey: np.ndarray, corners: np.ndarray, normals: np.ndarray, cell: float):
    """Edge points (4, n, 2) [px] across each side i -> i+1 and their weights (4, n) (gradient
    sums; 0 where no edge was found), or None if the sides are too short."""
    along = np.roll(corners, -1, axis=0) - corners
    length = np.linalg.norm(along, axis=1)
    coarse = max(COARSE_WINDOW_CELLS * cell, 2.0)
    margin = np.maximum(coarse + CORNER_MARGIN_PIXELS, CORNER_MARGIN_FRACTION * length)
    count = min(int(np.min(length - 2.0 * margin)), MAX_EDGE_POINTS)
    if count < MIN_EDGE_POINTS:
        return None
    t = np.linspace(0.0, 1.0, count)[None, :] * (length - 2.0 * margin)[:, None] + margin[:, None]
    base = corners[:, None, :] + (t / length[:, None])[:, :, None] * along[:, None, :]
    # Coarse: the outermost step, at the strongest gradient of its run.
    step = float(np.clip(COARSE_STEP_CELLS * cell, COARSE_STEP_MIN, COARSE_STEP_MAX))
    across = np.arange(-coarse, coarse + 0.5 * step, step)
    mid = 0.5 * (across[1:] + across[:-1])
    gradient = _profile_gradient(grey, base, normals, np.zeros((4, count)), across, rising_only=True)
    strong = (gradient >= STEP_FRACTION * gradient.max(axis=-1, keepdims=True)) & (gradient > 0.0)
    last = gradient.shape[-1] - 1
    outermost = last - np.argmax(strong[..., ::-1], axis=-1)
    run = np.cumsum(~strong[..., ::-1], axis=-1)[..., ::-1]  # constant along a run of strong samples
    in_run = strong & (run == np.take_along_axis(run, outermost[..., None], axis=-1))
    offset = mid[np.argmax(np.where(in_run, gradient, -1.0), axis=-1)]
    usable = strong.any(axis=-1)
    # Fine: the centroid of the gradient across the edge. The window holds this edge alone, so
    # the signed gradient is used: image noise then adds no mass of its own to either side.
    half = float(np.clip(FINE_WINDOW_CELLS * cell, FINE_WINDOW_MIN, FINE_WINDOW_MAX))
    across = np.arange(-half, half + 0.5 * EDGE_STEP, EDGE_STEP)
    mid = 0.5 * (across[1:] + across[:-1])
    for _ in range(FINE_PASSES):
        gradient = _profile_gradient(grey, base, normals, offset, across, rising_only=False)
        weight = gradient.sum(axis=-1)
        usable &= weight > 0.0
        offset = np.where(usable, offset + (gradient @ mid) / np.where(usable, weight, 1.0), offset)
    return base + offset[..., None] * normals[:, None, :], np.where(usable, weight, 0.0)


def _fit_lines(points: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Weighted total-least-squares lines (4, 3) [n_u, n_v, c] (n . x + c = 0, |n| = 1) through
    points (4, n, 2) with weights (4, n)."""
    centre = np.einsum("sn,snk->sk", weight, points) / weight.sum(axis=1, keepdims=True)
    spread = (points - centre[:, None, :]) * np.sqrt(weight)[..., None]
    _, _, vt = np.linalg.svd(spread, full_matrices=False)
    normal = vt[:, 1, :]
    return np.concatenate([normal, -np.einsum("sk,sk->s", normal, centre)[:, None]], axis=1)


def refine_corners(grey: np.ndarray, corners: np.ndarray, cells: int) -> np.ndarray | None:
    """Corners (4, 2) [px] of a dark square on a light margin, from a line fit to each side.

    Returns None when a side gives too few edge points or a corner would move more than
    ``MAX_SHIFT_CELLS`` cells.

    Args:
        grey: The image (H, W), float32.
        corners: Initial corners (4, 2) [px] in order around the square, within most of a
            cell of the true ones.
        cells: Cells along a side of the square (the search widths are fractions of a cell).
    """
    corners = np.asarray(corners, dtype=float)
    normals = _outward_normals(corners)
    cell = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1).mean() / cells
    found = _edge_points(grey, corners, normals, cell)
    if found is None:
        return None
    points, weight = found
    if np.any(np.count_nonzero(weight, axis=1) < MIN_EDGE_POINTS):
        return None
    lines = _fit_lines(points, weight)
    # Drop the points far from the first fit (a step of the code or of the background).
    residual = np.abs(np.einsum("snk,sk->sn", points, lines[:, :2]) + lines[:, 2:])
    spread = 1.4826 * np.array([np.median(r[w > 0]) for r, w in zip(residual, weight, strict=True)])
    weight = np.where(residual <= np.maximum(OUTLIER_PIXELS, 3.0 * spread)[:, None], weight, 0.0)
    if np.any(np.count_nonzero(weight, axis=1) < MIN_EDGE_POINTS):
        return None
    lines = _fit_lines(points, weight)
    # Corner i joins side i - 1 (corner i-1 -> i) and side i (corner i -> i+1).
    h = np.cross(np.roll(lines, 1, axis=0), lines)
    if np.any(np.abs(h[:, 2]) < 1e-12):
        return None
    refined = h[:, :2] / h[:, 2:]
    if not np.all(np.isfinite(refined)) or np.max(np.linalg.norm(refined - corners, axis=1)) > MAX_SHIFT_CELLS * cell:
        return None
    return refined


def has_quiet_zone(grey: np.ndarray, corners: np.ndarray, cells: int) -> bool:
    """Whether the quad ``corners`` (4, 2) [px] is a marker's black square: along every side,
    half a cell inside is darker than half a cell outside by at least ``QUIET_ZONE_CONTRAST``
    of the largest such difference, and by ``MIN_CONTRAST`` grey levels.

    A quad inside the black square (the code's outline) has the black border, not the white
    quiet zone, outside it and fails.
    """
    corners = np.asarray(corners, dtype=float)
    normals = _outward_normals(corners)
    along = np.roll(corners, -1, axis=0) - corners
    cell = np.linalg.norm(along, axis=1).mean() / cells
    t = np.linspace(QUIET_SAMPLE_SPAN[0], QUIET_SAMPLE_SPAN[1], QUIET_SAMPLES)
    base = corners[:, None, :] + t[None, :, None] * along[:, None, :]
    offset = 0.5 * cell * normals[:, None, :]
    values = _sample(grey, np.concatenate([base - offset, base + offset], axis=1))
    difference = np.median(values[:, QUIET_SAMPLES:], axis=1) - np.median(values[:, :QUIET_SAMPLES], axis=1)
    return bool(difference.min() >= max(MIN_CONTRAST, QUIET_ZONE_CONTRAST * difference.max()))


class MarkerDetector:
    """Detects ``marker`` (its family's dictionary, its id only) in images of the ``intrinsics`` camera.

    Args:
        marker: The marker to find; other ids of the family are ignored.
        intrinsics: The camera (image size, and pixels -> image coordinates).
        refinement: One of ``REFINEMENTS``. ``"edges"`` keeps OpenCV's sub-pixel corners for
            a square whose line fit fails (a side a few pixels long); ``"subpix"`` and
            ``"none"`` are OpenCV's corners as they come, kept as baselines.

    Each found square must pass ``has_quiet_zone`` (dark just inside each side, light just
    outside). When OpenCV's first pass does not find the marker, a second pass runs with
    ``minMarkerDistanceRate`` lowered to ``QUIET_ZONE_CELLS / (8 cells)``: OpenCV merges
    candidates closer than that rate times their perimeter and keeps only the largest, and
    on a dark background the outline of the marker's white board (one quiet zone outside
    the black square) is such a candidate, which then fails to decode (1 to 5 views in 200
    were missed). The lowered rate keeps the two apart, but at times lets a quad cut up to
    most of a cell inside the black square decode in its place: ``"edges"`` moves its corners
    onto the square's sides (its search starts that far off), and the quiet-zone test
    rejects what is left inside (``"subpix"`` can still return such a quad, 10 px off).
    """

    def __init__(self, marker: Marker, intrinsics: Intrinsics, refinement: str = "edges"):
        if refinement not in REFINEMENTS:
            raise CameraError(f"refinement must be one of {list(REFINEMENTS)}, got {refinement!r}")
        self.marker = marker
        self.intrinsics = intrinsics
        self.refinement = refinement
        self._detectors = []
        for rate in (None, QUIET_ZONE_CELLS / (8.0 * marker.cells)):
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = (
                cv2.aruco.CORNER_REFINE_NONE if refinement == "none" else cv2.aruco.CORNER_REFINE_SUBPIX
            )
            if rate is not None:
                params.minMarkerDistanceRate = rate
            self._detectors.append(cv2.aruco.ArucoDetector(marker.dictionary, params))
        self._missing = np.full((4, 2), np.nan)

    def grey(self, image: np.ndarray) -> np.ndarray:
        """The image as uint8 grey (H, W): RGB (H, W, 3) converted, grey passed through."""
        image = np.asarray(image)
        expected = (self.intrinsics.height, self.intrinsics.width)
        if image.shape[:2] != expected or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise CameraError(
                f"image must be (height, width, 3) RGB or (height, width) grey with (height, width) = "
                f"{expected} (camera.resolution {list(self.intrinsics.resolution)}), got shape {image.shape}"
            )
        if image.dtype != np.uint8:
            raise CameraError(f"image must be uint8, got {image.dtype}")
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image

    def _find(self, grey: np.ndarray, grey_float: np.ndarray) -> np.ndarray | None:
        """The corners (4, 2) [px] of the largest square with the marker's id that has a quiet zone."""
        for detector in self._detectors:
            corners, ids, _ = detector.detectMarkers(grey)
            ids = np.asarray(ids).reshape(-1) if len(corners) else np.empty(0, dtype=int)
            squares = []
            for found, i in zip(corners, ids, strict=True):
                if int(i) != self.marker.id:
                    continue
                square = found.reshape(4, 2).astype(float)
                if self.refinement == "edges":
                    refined = refine_corners(grey_float, square, self.marker.cells)
                    square = square if refined is None else refined
                if has_quiet_zone(grey_float, square, self.marker.cells):
                    squares.append(square)
            if squares:
                # Two copies of the same id cannot both be the target: the largest is the nearest.
                return max(squares, key=lambda c: abs(cv2.contourArea(c.astype(np.float32))))
        return None

    def detect(self, image: np.ndarray) -> Detection:
        """The marker's corners in ``image`` (RGB or grey, uint8, the camera's resolution)."""
        grey = self.grey(image)
        grey_float = grey.astype(np.float32)
        pixels = self._find(grey, grey_float)
        if pixels is None:
            return Detection(False, self._missing.copy(), self._missing.copy())
        return Detection(True, pixels, self.intrinsics.from_pixels(pixels))
