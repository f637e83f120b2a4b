"""The client's camera: the simulator's frame stream received, reassembled, decoded and run
through the gate-corner detector, giving the deployable observation's corner features with
each frame's capture time.

The stream (docs/competition.md; the format is official, the doubling second-hand): UDP
datagrams on the camera port (5600), each a 24-byte ``<IHHIIQ>`` header (frame_id,
chunk_id, total_chunks, jpeg_size, payload_size, sim_time_ns) and a slice of a 640x360
JPEG (``icarus.bridge.codecs``). ``FrameReceiver`` reads it on a thread of its own, so the
control loop never waits on a decode: it assembles (``codecs.FrameAssembler``: duplicates,
reordering, lost and lying chunks cost one frame), keeps only the newest complete frame of
each batch (older ones are *superseded*: the pilot would act on the newest anyway), decodes
it (``icarus.camera.render.decode_jpeg``) and detects its gates (``icarus.camera.detector``,
as ``icarus.camera.frames`` does: the target by size, or tracked with the race status's
active gate). A frame that does not decode or is not the camera's size is counted and
dropped; nothing a datagram holds raises.

Capture time. ``sim_time_ns`` is on the simulator's clock. Where it agrees with the MAVLink
clock (``PeerLink.peer_now``: within ``CLOCK_AGREEMENT`` of a frame's arrival, as on
``icarus sim-server``, where both are its simulated time) a frame's age is measured on that
clock, so it includes the simulator's render and send time; otherwise on the stream's own
clock, offset by its least-delayed frame (ages then miss the pipeline's minimum delay).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..camera.model import CameraConfig
from ..errors import IcarusUserError
from .codecs import CameraChunk, FrameAssembler, PacketError
from .link import format_address

CAMERA_PORT = 5600  # the client's camera port (the official example's)
#: Frame capture and MAVLink clocks are taken as one when a frame arrives within this of
#: its capture on the MAVLink clock (s).
CLOCK_AGREEMENT = 1.0
_BATCH = 256  # datagrams read per wake of the thread: a flood cannot starve the pilot


@dataclass(frozen=True)
class DetectedFrame:
    """One frame through the detector."""

    frame_id: int
    sim_time_ns: int  # the capture time the stream stamped
    capture: float  # s, on the peer's clock (see the module docstring)
    features: np.ndarray  # (2, 4, 3) gate0 / gate1 corners (u_n, v_n, visible)
    arrival: float  # s, local monotonic: its last chunk read
    ready: float  # s, local monotonic: detection done
    on_peer_clock: bool  # capture is on the MAVLink clock (else the stream's own)


@dataclass
class CameraStats:
    datagrams: int = 0
    bad_chunks: int = 0  # datagrams that are not a chunk (short, lying payload size, ...)
    superseded: int = 0  # complete frames a newer one replaced before detection
    undecodable: int = 0  # complete frames that are not a JPEG of the camera's size
    detected: int = 0
    first_id: int | None = None
    last_id: int | None = None
    transport: list[float] = field(default_factory=list)  # capture -> last chunk read, s
    detection: list[float] = field(default_factory=list)  # last chunk -> features, s
    ids: deque = field(default_factory=lambda: deque(maxlen=4096))  # detected frame ids


class FrameReceiver:
    """The camera stream on ``listen`` (udp:HOST:PORT), detected frame by frame.

    ``start()`` runs it on a thread; ``feed(packets)`` (tests) and ``poll(timeout)`` run it
    in the caller's. ``latest`` is the newest ``DetectedFrame`` (None before any)."""

    def __init__(self, listen: tuple[str, int], camera: CameraConfig | None = None,
                 gate=None, peer_now: Callable[[float], float | None] | None = None,
                 active_gate: Callable[[], int] | None = None):
        from ..camera.detector import DetectorConfig, GateDetector, GateTracker

        self.camera = camera or CameraConfig()
        known = {} if gate is None else {  # the course's gates, as a team knows them
            "gate_size": gate.size, "frame_ratio": (gate.size + 2 * gate.frame_width) / gate.size}
        self.detector = GateDetector(self.camera, DetectorConfig(**known))
        self.tracker = GateTracker(self.detector) if self.camera.target == "tracker" else None
        self.peer_now = peer_now
        self.active_gate = active_gate or (lambda: 0)
        self.assembler = FrameAssembler()
        self.stats = CameraStats()
        self.latest: DetectedFrame | None = None
        self._own_offset: float | None = None  # stream clock - local clock, least delayed
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(listen)
        except OSError as exc:
            self.sock.close()
            raise IcarusUserError(
                f"cannot receive the camera stream on {format_address(listen)} ({exc}); set "
                "backend option camera_listen=udp:HOST:PORT to the port the simulator streams "
                f"frames to ({CAMERA_PORT} by default)") from None
        self.sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    # --- running ----------------------------------------------------------------------

    def start(self) -> FrameReceiver:
        self._thread = threading.Thread(target=self._run, name="icarus-camera", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll(0.05)

    def poll(self, timeout: float = 0.0) -> int:
        """Read what arrived within ``timeout`` s (at most one batch), detect the newest
        complete frame; returns the datagrams read."""
        try:
            ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        except (OSError, ValueError):  # closed
            return 0
        if not ready:
            return 0
        packets = []
        for _ in range(_BATCH):
            try:
                packets.append(self.sock.recv(65536))
            except (BlockingIOError, InterruptedError, OSError):
                break
        self.feed(packets, time.monotonic())
        return len(packets)

    def feed(self, packets: list[bytes], arrival: float | None = None) -> DetectedFrame | None:
        """Chunks as datagrams: assemble, then detect the newest frame they complete."""
        arrival = time.monotonic() if arrival is None else arrival
        stats = self.stats
        newest = None
        for data in packets:
            stats.datagrams += 1
            try:
                done = self.assembler.push(CameraChunk.unpack(data))
            except PacketError:
                stats.bad_chunks += 1
                continue
            if done is not None:
                if newest is not None:
                    stats.superseded += 1
                newest = done
        return None if newest is None else self._detect(*newest, arrival)

    def _detect(self, frame_id: int, sim_time_ns: int, jpeg: bytes,
                arrival: float) -> DetectedFrame | None:
        from ..camera.render import decode_jpeg

        stats = self.stats
        try:
            image = decode_jpeg(jpeg)
            if self.tracker is not None:
                features = self.tracker(image, int(self.active_gate()))
            else:
                features = self.detector(image)
        except IcarusUserError:  # not a JPEG, or not of the camera's size
            stats.undecodable += 1
            return None
        ready = time.monotonic()
        capture, on_peer = self._capture_time(sim_time_ns / 1e9, arrival)
        frame = DetectedFrame(frame_id, sim_time_ns, capture, features, arrival, ready, on_peer)
        stats.detected += 1
        stats.first_id = frame_id if stats.first_id is None else min(stats.first_id, frame_id)
        stats.last_id = frame_id if stats.last_id is None else max(stats.last_id, frame_id)
        stats.ids.append(frame_id)
        stats.detection.append(ready - arrival)
        with self._lock:
            self.latest = frame
        return frame

    def _capture_time(self, stamp: float, arrival: float) -> tuple[float, bool]:
        """The capture time on the peer's clock, and whether it is the MAVLink clock."""
        offset = stamp - arrival
        self._own_offset = offset if self._own_offset is None else max(self._own_offset, offset)
        peer = self.peer_now(arrival) if self.peer_now is not None else None
        if peer is not None and abs(peer - stamp) <= CLOCK_AGREEMENT:
            self.stats.transport.append(peer - stamp)
            return stamp, True
        # the stream's own clock: as if its least-delayed frame had taken no time
        shift = 0.0 if peer is None else peer - arrival
        return stamp - self._own_offset + shift, False

    def frame(self) -> DetectedFrame | None:
        """The newest detected frame (thread-safe)."""
        with self._lock:
            return self.latest

    def reset(self) -> None:
        """A new race: forget the frames and the tracker's last target."""
        with self._lock:
            self.latest = None
        if self.tracker is not None:
            self.tracker.reset()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.sock.close()

    # --- figures ----------------------------------------------------------------------

    def figures(self) -> dict:
        """Frame counts and loss: a frame id between the first and the last detected that
        was never detected is lost (in transport, incomplete, corrupt or superseded)."""
        s, a = self.stats, self.assembler
        span = 0 if s.first_id is None else s.last_id - s.first_id + 1
        return {
            "frames_detected": s.detected,
            "frames_in_span": span,
            "frame_loss": None if not span else 1.0 - s.detected / span,
            "frames_incomplete": a.frames_lost,
            "frames_corrupt": a.frames_corrupt,
            "frames_superseded": s.superseded,
            "frames_undecodable": s.undecodable,
            "bad_chunks": s.bad_chunks,
            "refused_chunks": a.refused,
            "duplicate_chunks": a.duplicates,
            "stream_restarts": a.restarts,
            "datagrams": s.datagrams,
        }
