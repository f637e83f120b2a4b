"""Gate corners from camera frames: the deployable observation's features from pixels.

``find_gates(image, camera)`` finds every gate opening in an RGB frame (decoded JPEG):

1. **colour**: the bright orange of the frames, a threshold in HSV (hue 0-25 or 165-180 of
   OpenCV's 180, saturation and value >= 90);
2. **openings**: the contours of the mask with their two-level hierarchy; each *hole* (a
   dark region enclosed by orange) is a candidate opening, the hole of one frame;
3. **corners**: a 4-gon fitted to the hole's convex hull, then each side refitted as a
   line through the hole's boundary points along it (least squares) and the corners taken
   as the intersections of adjacent sides (sub-pixel; half a pixel added for OpenCV's
   pixel-centre indexing), ordered as ``icarus.camera.model`` orders a gate seen from the front:
   top-left, top-right, bottom-right, bottom-left of the image, i.e. clockwise on screen
   from the corner nearest the upper-left diagonal;
4. **rejection**: a hole too small (``min_area``), not filling its 4-gon (``min_fill``: a
   hole cut by a nearer frame) or, with the gate's known size, one a square cannot have
   made (PnP, ``cv2.SOLVEPNP_IPPE_SQUARE``: corner reprojection error above
   ``max_reprojection`` px; the check does not depend on the size, the distance does) is
   dropped. PnP also gives each opening's distance;
5. **frames cut by the image border**: a frame that touches the border with no closed
   opening (a near gate partly out of view) is kept as a gate with no corners, so it keeps
   its place in the size order below (its corners read invisible).

``select_gates(gates, camera, prior)`` turns the openings into the deployable observation's
``gate0_corners`` and ``gate1_corners`` (``(2, 4, 3)``: ``(u_n, v_n, visible)``, the
convention of ``icarus.camera.model.corner_features``). The target is chosen:

- **with a prior** (the same ``(2, 4, 3)`` features predicted for this frame: the last
  frame's output, shifted when the active gate index advances, or the projection of an
  estimated pose), each slot takes the opening nearest its prior's visible corners (mean
  corner distance, under ``max(prior_radius, half the prior's extent)`` px), its corners in
  the order (of the 8 symmetries of a square) that fits the prior best, so a detector that
  tracks keeps the corner order it started with;
- **without one** (or when the prior's slot is empty or matches nothing), by size: the
  gate whose frame covers the most pixels (the nearest, for gates of equal size; a cut
  frame included) is the target, the next the gate after it, corners in the front-view
  order above.

``GateDetector`` bundles both with its settings; ``GateTracker`` feeds each frame's output
back as the next frame's prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..errors import IcarusUserError
from .model import CameraConfig
from .render import check_image

GATES_SHOWN = 2  # the deployable observation's gate0 and gate1


class DetectorConfig(BaseModel):
    """Settings of the gate-corner detector (pixels of the camera's image)."""

    model_config = ConfigDict(extra="forbid")

    hue_low: int = Field(25, ge=0, le=180, description="Orange: OpenCV hue 0..hue_low ...")
    hue_high: int = Field(165, ge=0, le=180, description="... and hue_high..180 (red).")
    min_saturation: int = Field(90, ge=0, le=255, description="HSV saturation threshold.")
    min_value: int = Field(90, ge=0, le=255, description="HSV value threshold.")
    min_area: float = Field(40.0, ge=1, description="Smallest opening kept, px^2.")
    min_fill: float = Field(
        0.85, gt=0, le=1, description="Opening area / its 4-gon's area, at least.")
    gate_size: float | None = Field(
        1.5, gt=0, description="Inner opening side, m, for PnP (None: no PnP).")
    max_reprojection: float = Field(
        4.0, gt=0, description="PnP: corner reprojection error at most, px (+2 % of size).")
    min_cut_area: float = Field(
        400.0, ge=0, description="A frame cut by the image border counts from this size, "
        "px^2 (inside its outer edge).")
    frame_ratio: float = Field(
        1.2, gt=1, le=10, description="A gate's outer edge over its opening side (ICARUS's "
        "tracks: (1.0 + 2 x 0.1) / 1.0; the competition's: 2.7 / 1.5): the apparent size of "
        "gates whose frames merge in the image or are cut by its border.")
    prior_radius: float = Field(
        40.0, gt=0, description="A prior matches an opening within this many px (or half "
        "the prior's extent, whichever is larger).")


@dataclass(frozen=True)
class DetectedGate:
    """One gate opening found in a frame."""

    corners: np.ndarray | None  # (4, 2) px (u, v), front-view order; None: cut, not closed
    area: float  # px^2 of the opening (0 when cut)
    ring_area: float  # px^2 inside the frame's outer edge in the image (its apparent size)
    distance: float | None  # m, camera to the opening's centre (PnP), None without PnP
    reprojection: float | None  # px, PnP corner reprojection error


def _order_front_view(corners: np.ndarray) -> np.ndarray:
    """(4, 2) corners clockwise on screen from the one nearest the upper-left diagonal."""
    centre = corners.mean(axis=0)
    angle = np.arctan2(corners[:, 1] - centre[1], corners[:, 0] - centre[0])
    order = np.argsort(angle)  # increasing angle with v down: clockwise on screen
    corners = corners[order]
    angle = angle[order]
    off = np.abs(np.angle(np.exp(1j * (angle + 0.75 * np.pi))))  # from -135 deg
    return np.roll(corners, -int(np.argmin(off)), axis=0)


def _refine_sides(contour: np.ndarray, quad: np.ndarray) -> np.ndarray | None:
    """Corners as intersections of lines fitted to the boundary points of each side."""
    import cv2

    points = contour.reshape(-1, 2).astype(np.float64)
    lines = []
    for k in range(4):
        a, b = quad[k], quad[(k + 1) % 4]
        side = b - a
        length = np.linalg.norm(side)
        if length < 2.0:
            return None
        t = (points - a) @ side / length**2
        dist = np.abs((points - a) @ np.array([-side[1], side[0]]) / length)
        near = (t > 0.15) & (t < 0.85) & (dist < max(2.0, 0.08 * length))
        if near.sum() < 3:
            lines.append((a, side / length))  # too few points: keep the hull's side
            continue
        vx, vy, x0, y0 = cv2.fitLine(points[near].astype(np.float32), cv2.DIST_HUBER, 0,
                                     0.01, 0.01).reshape(-1)
        lines.append((np.array([x0, y0], dtype=np.float64), np.array([vx, vy], np.float64)))
    out = np.empty((4, 2))
    for k in range(4):  # corner k joins side k-1 and side k
        (p, d), (q, e) = lines[k - 1], lines[k]
        matrix = np.array([d, -e]).T
        if abs(np.linalg.det(matrix)) < 1e-6:
            return None
        s = np.linalg.solve(matrix, q - p)[0]
        out[k] = p + s * d
    if np.linalg.norm(out - quad, axis=1).max() > 0.25 * np.linalg.norm(quad[2] - quad[0]):
        return None  # the refit ran off: keep nothing rather than a wild corner
    return out


def _intrinsics(camera: CameraConfig) -> np.ndarray:
    return np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0, 0, 1.0]])


def _pnp(corners: np.ndarray, camera: CameraConfig, size: float) -> tuple[float, float]:
    """(distance m, reprojection error px) of a square opening of side ``size``."""
    import cv2

    h = size / 2
    # top-left, top-right, bottom-right, bottom-left (x right, y up): IPPE_SQUARE's order
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, corners.astype(np.float64), _intrinsics(camera), None,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return float("nan"), float("inf")
    back, _ = cv2.projectPoints(obj, rvec, tvec, _intrinsics(camera), None)
    error = float(np.linalg.norm(back.reshape(4, 2) - corners, axis=1).max())
    return float(np.linalg.norm(tvec)), error


def _opening(contour: np.ndarray, camera: CameraConfig, config: DetectorConfig
             ) -> DetectedGate | None:
    """The gate opening a hole contour outlines, or None if it is not one."""
    import cv2

    area = float(cv2.contourArea(contour))
    if area < config.min_area:
        return None
    hull = cv2.convexHull(contour)
    quad = cv2.approxPolyN(hull, 4, ensure_convex=True).reshape(-1, 2).astype(np.float64)
    if quad.shape != (4, 2):
        return None
    quad_area = float(cv2.contourArea(quad.astype(np.float32)))
    if quad_area <= 0 or area / quad_area < config.min_fill:
        return None
    # OpenCV's pixel centres are at integers, icarus.camera's at half-integers (pixel i
    # spans [i, i + 1)): +0.5 px, which leaves no bias on clean frames (measured: mean
    # radial error -0.06 px over 48 corners)
    corners = _refine_sides(contour, _order_front_view(quad))
    if corners is None:
        return None
    corners = _order_front_view(corners + 0.5)
    distance = reprojection = None
    if config.gate_size is not None:
        distance, reprojection = _pnp(corners, camera, config.gate_size)
        extent = float(np.linalg.norm(corners[2] - corners[0]))
        if not reprojection <= config.max_reprojection + 0.02 * extent:
            return None
    return DetectedGate(corners, area, 0.0, distance, reprojection)


def _cut_corners(component: np.ndarray, camera: CameraConfig, config: DetectorConfig
                 ) -> np.ndarray | None:
    """(4, 2) corners of a gate whose frame the image border cuts, or None: the image border
    closes the frame's opening, the opening's 4-gon is fitted as for a whole gate, and its
    corners on the border (where the frame leaves the image) are put outside the image, so
    they read invisible; the others are the gate's own inner corners."""
    import cv2

    h, w = component.shape
    closed = component.copy()
    closed[0, :] = closed[-1, :] = 1
    closed[:, 0] = closed[:, -1] = 1
    contours, hierarchy = cv2.findContours(closed, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return None
    best: tuple[float, np.ndarray] | None = None
    for contour, (_, _, _, parent) in zip(contours, hierarchy[0], strict=True):
        if parent < 0:
            continue
        points = contour.reshape(-1, 2)
        on_border = (points[:, 0] <= 1) | (points[:, 1] <= 1) | (points[:, 0] >= w - 2) | (
            points[:, 1] >= h - 2)
        # the frame's opening lies on the border along one cut side; the dark outside of
        # the frame along most of its boundary
        if not on_border.any() or on_border.mean() > 0.4:
            continue
        area = float(cv2.contourArea(contour))
        if area < config.min_area:
            continue
        hull = cv2.convexHull(contour)
        quad = cv2.approxPolyN(hull, 4, ensure_convex=True).reshape(-1, 2).astype(np.float64)
        if quad.shape != (4, 2):
            continue
        quad_area = float(cv2.contourArea(quad.astype(np.float32)))
        if quad_area <= 0 or area / quad_area < config.min_fill:
            continue
        corners = _refine_sides(contour, _order_front_view(quad))
        if corners is None:
            continue
        corners = _order_front_view(corners + 0.5)
        border = (corners[:, 0] <= 2.5) | (corners[:, 1] <= 2.5) | (
            corners[:, 0] >= w - 2.5) | (corners[:, 1] >= h - 2.5)
        if border.all():
            continue
        corners[border] = -1.0  # beyond the image: invisible
        if best is None or area > best[0]:
            best = (area, corners)
    return None if best is None else best[1]


def find_gates(image: np.ndarray, camera: CameraConfig | None = None,
               config: DetectorConfig | None = None) -> list[DetectedGate]:
    """Every gate in ``image`` ((H, W, 3) RGB uint8), largest frame first: each opening
    found, and each frame cut by the image border whose opening is not closed (``corners``
    None: its corners are reported invisible, but it keeps its place in the size order)."""
    import cv2

    camera = camera or CameraConfig()
    config = config or DetectorConfig()
    check_image(image, camera)
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    hue, sat, val = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    mask = (((hue <= config.hue_low) | (hue >= config.hue_high))
            & (sat >= config.min_saturation) & (val >= config.min_value)).astype(np.uint8)
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    found: list[DetectedGate] = []
    if hierarchy is None:
        return found
    links = hierarchy[0]
    h, w = mask.shape
    for k, (_, _, child, parent) in enumerate(links):
        if parent >= 0:  # a hole: visited from its frame's outer boundary
            continue
        ring_area = float(cv2.contourArea(contours[k]))
        openings = []
        orange = ring_area
        while child >= 0:
            orange -= float(cv2.contourArea(contours[child]))
            gate = _opening(contours[child], camera, config)
            if gate is not None:
                openings.append(gate)
            child = links[child][0]
        x, y, bw, bh = cv2.boundingRect(contours[k])
        cut = x <= 0 or y <= 0 or x + bw >= w or y + bh >= h
        r2 = config.frame_ratio ** 2
        alone = len(openings) == 1 and not cut
        for gate in openings:
            # one whole gate: its outer edge; frames merged in the image or cut by the border
            # (a near gate's frame across a far one): each opening's own frame, from its area
            found.append(DetectedGate(gate.corners, gate.area,
                                      ring_area if alone else gate.area * r2, gate.distance,
                                      gate.reprojection))
        if cut:  # orange no opening explains: a near frame cut by the border, not closed
            unexplained = orange - sum(g.area for g in openings) * (r2 - 1)
            size = unexplained * r2 / (r2 - 1)
            if size >= config.min_cut_area and (not openings or unexplained > 0.5 * orange):
                component = np.zeros_like(mask)
                cv2.drawContours(component, contours, k, 1, thickness=cv2.FILLED)
                found.append(DetectedGate(_cut_corners(component & mask, camera, config), 0.0,
                                          size, None, None))
    found.sort(key=lambda g: (-g.ring_area, -g.area))
    return found


_SYMMETRIES = [np.roll(np.arange(4), -k) if not mirror else np.roll(np.arange(4)[::-1], -k)
               for mirror, k in product((False, True), range(4))]


def _features(corners: np.ndarray, camera: CameraConfig) -> np.ndarray:
    """(4, 3) (u_n, v_n, visible) of pixel corners; outside the image: (0, 0, 0)."""
    u, v = corners[:, 0], corners[:, 1]
    inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    out = np.stack([(u - camera.cx) / camera.cx, (v - camera.cy) / camera.cy,
                    np.ones(4)], axis=1)
    return np.where(inside[:, None], out, 0.0)


def _pixels(features: np.ndarray, camera: CameraConfig) -> np.ndarray:
    return np.stack([features[..., 0] * camera.cx + camera.cx,
                     features[..., 1] * camera.cy + camera.cy], axis=-1)


def check_features(features: np.ndarray, name: str = "prior") -> np.ndarray:
    """``features`` as a float (2, 4, 3) array, or a one-line error."""
    array = np.asarray(features, dtype=np.float64)
    if array.shape != (GATES_SHOWN, 4, 3) or not np.isfinite(array).all():
        raise IcarusUserError(
            f"{name} of shape {array.shape}: give finite (2, 4, 3) corner features "
            "(u_n, v_n, visible) of gate0 and gate1, as the deployable observation holds them")
    return array


def select_gates(gates: list[DetectedGate], camera: CameraConfig | None = None,
                 prior: np.ndarray | None = None,
                 config: DetectorConfig | None = None) -> np.ndarray:
    """(2, 4, 3) features of gate0 and gate1 from the openings ``gates`` (module docstring:
    by the prior where it has corners, else by size)."""
    camera = camera or CameraConfig()
    config = config or DetectorConfig()
    out = np.zeros((GATES_SHOWN, 4, 3))
    free = list(range(len(gates)))
    slots = list(range(GATES_SHOWN))
    if prior is not None:
        prior = check_features(prior)
        unmatched = []
        for slot in slots:
            seen = prior[slot, :, 2] > 0.5
            if not seen.any():
                unmatched.append(slot)
                continue
            want = _pixels(prior[slot], camera)
            radius = max(config.prior_radius, 0.5 * float(np.ptp(want[seen], axis=0).max()))
            best = None
            for i in free:
                if gates[i].corners is None:
                    continue
                for order in _SYMMETRIES:
                    corners = gates[i].corners[order]
                    both = seen & (corners[:, 0] >= 0)  # a cut frame's corners off the image
                    if not both.any():
                        continue
                    cost = float(np.linalg.norm(corners[both] - want[both], axis=1).mean())
                    if cost < radius and (best is None or cost < best[0]):
                        best = (cost, i, order)
            if best is None:
                unmatched.append(slot)
                continue
            _, i, order = best
            out[slot] = _features(gates[i].corners[order], camera)
            free.remove(i)
        slots = unmatched
    for slot in slots:  # by size: the largest remaining opening first
        if not free:
            break
        i = free.pop(0)
        if gates[i].corners is not None:  # a cut frame without corners stays invisible
            out[slot] = _features(gates[i].corners, camera)
    return out


class GateDetector:
    """Frame -> the deployable observation's ``gate0_corners`` and ``gate1_corners``."""

    def __init__(self, camera: CameraConfig | None = None, config: DetectorConfig | None = None):
        self.camera = camera or CameraConfig()
        self.config = config or DetectorConfig()

    def find(self, image: np.ndarray) -> list[DetectedGate]:
        """Every opening in ``image``, largest first."""
        return find_gates(image, self.camera, self.config)

    def __call__(self, image: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        """(2, 4, 3) features of ``image``'s target gate and the gate after it."""
        return select_gates(self.find(image), self.camera, prior, self.config)


class GateTracker:
    """A detector that uses its last output as the prior of the next frame.

    ``tracker(image, active_gate)``: when the active gate index (the race status) advances,
    the gate after the target becomes the target's prior and the next slot starts empty.
    """

    def __init__(self, detector: GateDetector | None = None):
        self.detector = detector or GateDetector()
        self.last: np.ndarray | None = None
        self.active: int | None = None

    def reset(self) -> None:
        """Forget the last frame (a new race)."""
        self.last, self.active = None, None

    def __call__(self, image: np.ndarray, active_gate: int) -> np.ndarray:
        """(2, 4, 3) features of ``image``, tracked from the last frame."""
        prior = self.last
        if prior is not None and self.active is not None and active_gate != self.active:
            shifted = np.zeros_like(prior)
            if active_gate == self.active + 1:
                shifted[0] = prior[1]
            prior = shifted
        features = self.detector(image, prior)
        self.last, self.active = features, active_gate
        return features
