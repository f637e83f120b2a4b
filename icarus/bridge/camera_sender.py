"""``icarus sim-server``'s camera: frames of the drone's view, streamed as the competition
simulator streams them (``icarus.bridge.codecs``: ``<IHHIIQ>`` chunks, each sent twice, to
the client's camera port).

At each frame the camera is due (``--camera-hz``, 30 by default, on the simulated clock)
the physics loop hands ``FrameSender`` a snapshot: the drone's position and attitude and the
simulated time, which is the frame's capture time (``sim_time_ns``). A thread of its own
renders it (``icarus.camera.render.CourseRenderer``: MuJoCo offscreen, so the physics stays
on the wall clock while a frame renders), encodes the JPEG and sends it. A frame due while
the last one still renders is not captured (``skipped``: a camera slower than its rate
drops frames at the source, and the frame ids count only frames sent).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from .codecs import split_frame

JPEG_QUALITY = 70


class FrameSender:
    """Renders snapshots on a thread and sends each frame's chunks through ``send``."""

    def __init__(self, track, mode: str, send: Callable[[list[bytes]], None]):
        self.track, self.mode, self.send = track, mode, send
        self.frame_id = 0  # frames sent
        self.skipped = 0  # frames due while the last one rendered
        self.render_seconds: list[float] = []
        self._job: tuple[np.ndarray, np.ndarray, int] | None = None
        self._wake = threading.Condition()
        self._busy = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="icarus-sim-camera", daemon=True)
        self._thread.start()

    def capture(self, position: np.ndarray, quaternion: np.ndarray, time_ns: int) -> None:
        """A frame is due: the drone's pose now (ICARUS frames) and the simulated time."""
        with self._wake:
            if self._busy or self._job is not None:
                self.skipped += 1
                return
            self._job = (np.array(position, dtype=np.float64),
                         np.array(quaternion, dtype=np.float64), int(time_ns))
            self._wake.notify()

    def _run(self) -> None:
        import time

        from ..camera import CameraConfig
        from ..camera.render import CourseRenderer, encode_jpeg

        camera = CameraConfig()
        renderer = None
        try:
            while True:
                with self._wake:
                    while self._job is None and not self._stop:
                        self._wake.wait()
                    if self._stop:
                        return
                    job, self._job, self._busy = self._job, None, True
                start = time.monotonic()
                if self.mode == "render":
                    if renderer is None:  # its OpenGL context belongs to this thread
                        renderer = CourseRenderer(self.track, camera)
                    image = renderer(job[0], job[1])
                else:
                    image = np.full((camera.height, camera.width, 3), (10, 10, 14), np.uint8)
                jpeg = encode_jpeg(image, quality=JPEG_QUALITY)
                self.render_seconds.append(time.monotonic() - start)
                self.frame_id += 1
                self.send([c.pack() for c in split_frame(self.frame_id, jpeg, job[2])])
                with self._wake:
                    self._busy = False
        finally:
            if renderer is not None:
                renderer.close()

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._thread.join(timeout=2.0)
