"""The deployable observation's gate corners from pixels: ``[env.camera] source = "frames"``.

With the camera model (``source = "model"``, the default) the env projects the true gate
corners (``icarus.camera.model.corner_features``). With ``source = "frames"`` each camera frame
is what a competition pilot gets: for every env that captures a frame this control step,

1. ``icarus.camera.render.CourseRenderer`` renders the env's track from the drone's pose with the
   camera model (``frame_depth`` thick frames: the competition's are 0.26 m);
2. the frame is JPEG-encoded and decoded at ``jpeg_quality`` (the stream's compression);
3. ``icarus.camera.detector`` finds the openings and fills ``gate0_corners`` / ``gate1_corners``:
   the target is the largest gate in view (``target = "size"``, the default, measured the
   better) or is tracked from the env's last frame with the active gate index, the race
   status (``target = "tracker"``, ``GateTracker``).

The camera's rate, latency and history apply as with the model; its ``pixel_noise`` and
``dropout`` do not (the detector's own errors replace them). One renderer per distinct
track (MuJoCo offscreen, EGL), one tracker per env. A frame costs about 40 ms on this
machine's CPU (docs/results.md, "Gate corners from rendered frames"), so this source is
for evaluation and demonstration, not training.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..tracks.model import Gate, Track
from .model import CameraConfig


class RenderedCorners:
    """Per-env gate-corner features from rendered, JPEG-compressed, detected frames."""

    def __init__(self, camera: CameraConfig, num_envs: int, gate: Gate | None = None):
        from .detector import DetectorConfig, GateDetector, GateTracker
        from .render import check_renderable

        check_renderable(camera)
        self.camera = camera
        # the detector knows the course's gates (their opening and frame), as a team does
        known = {} if gate is None else {
            "gate_size": gate.size, "frame_ratio": (gate.size + 2 * gate.frame_width) / gate.size}
        detector = GateDetector(camera, DetectorConfig(**known))
        self.detector = detector
        self.trackers = [GateTracker(detector) for _ in range(num_envs)]
        self._renderers: dict[int, Any] = {}
        self.frames = 0  # frames rendered and detected so far

    def _renderer(self, track: Track):
        key = id(track)
        if key not in self._renderers:
            from .render import CourseRenderer

            self._renderers[key] = (track, CourseRenderer(track, self.camera,
                                                          depth=self.camera.frame_depth))
        return self._renderers[key][1]

    def reset(self, ids: np.ndarray) -> None:
        """New episodes in envs ``ids``: their trackers forget the last frame."""
        for i in ids:
            self.trackers[int(i)].reset()

    def __call__(self, ids: np.ndarray, tracks: list[Track], position: np.ndarray,
                 quaternion: np.ndarray, active_gate: np.ndarray) -> np.ndarray:
        """(len(ids), 2, 4, 3) features of the frames envs ``ids`` capture now."""
        from .render import decode_jpeg, encode_jpeg

        out = np.zeros((len(ids), 2, 4, 3))
        for k, i in enumerate(ids):
            image = self._renderer(tracks[k])(position[k], quaternion[k])
            image = decode_jpeg(encode_jpeg(image, self.camera.jpeg_quality))
            if self.camera.target == "size":
                out[k] = self.detector(image)
            else:
                out[k] = self.trackers[int(i)](image, int(active_gate[k]))
            self.frames += 1
        return out

    def close(self) -> None:
        for _, renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
