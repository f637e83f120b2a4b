"""Codecs of the competition simulator's own packets (teams' measurements of the 2026 AI
Grand Prix simulator; second-hand, docs: ../../shared/design/COMPETITION.md).

- **Race status**: the payload of a MAVLink ENCAPSULATED_DATA message, a type byte ``1``
  then little-endian ``<Q q q I q>``: sim_boot_time_ms, race_start_boot_time_ms (below 0
  while no race has started; it may announce a start still ahead of the clock),
  race_finish_time_ns (**since the simulator booted**, -1 until finished),
  active_gate_index, last_gate_race_time (race time of the last gate, in seconds). A lap is
  ``race_finish_time_ns / 1e9 - race_start_boot_time_ms / 1e3`` (the official example's
  reading, second-hand).
- **Track info**: ENCAPSULATED_DATA type byte ``2`` (gate poses; nulled in round 2). ICARUS
  reads nothing from it, and keeps its own packets off that type.
- **Camera**: 640x360 JPEG frames on UDP 5600, each sent as chunks; a chunk is a 24-byte
  little-endian header ``<I H H I I Q>`` (frame_id, chunk_id, total_chunks, jpeg_size,
  payload_size, sim_time_ns) and ``payload_size`` bytes of the JPEG. Every packet is sent
  twice, so the receiver de-duplicates by (frame_id, chunk_id); a frame is complete when
  all its chunks arrived; a newer complete frame makes older incomplete ones lost.
- **Set state** (ICARUS's own, not the competition's): an ENCAPSULATED_DATA payload, type
  byte ``0xC9`` (201, clear of the simulator's types) then little-endian ``<I I 13d>``:
  request id, random seed, then position NED (m), quaternion (w, x, y, z) body FRD to
  NED, velocity NED (m/s) and body rates FRD (rad/s), float64. ``icarus sim-server``
  teleports its drone there (the lockstep handshake of ``icarus.bridge.link``); the
  competition simulator does not know it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

RACE_STATUS_TYPE = 1
TRACK_INFO_TYPE = 2  # the simulator's gate list (ignored)
SET_STATE_TYPE = 0xC9  # ICARUS's teleport request
_RACE = struct.Struct("<BQqqIq")
_SET_STATE = struct.Struct("<BII13d")
_CHUNK = struct.Struct("<IHHIIQ")
CHUNK_HEADER_SIZE = _CHUNK.size  # 24


class PacketError(ValueError):
    """A packet that does not decode: its size or fields are wrong (the message says how)."""


@dataclass(frozen=True)
class RaceStatus:
    sim_boot_time_ms: int
    race_start_boot_time_ms: int
    race_finish_time_ns: int  # -1 until the race is finished
    active_gate_index: int
    last_gate_race_time: int

    @property
    def finished(self) -> bool:
        return self.race_finish_time_ns >= 0 and self.race_start_boot_time_ms >= 0

    @property
    def started(self) -> bool:
        """The race is on: a start time that the simulator's clock has reached."""
        return 0 <= self.race_start_boot_time_ms <= self.sim_boot_time_ms

    @property
    def lap_time(self) -> float | None:
        """Finish minus start, s (both on the simulator's boot clock); None until finished."""
        if not self.finished:
            return None
        return self.race_finish_time_ns / 1e9 - self.race_start_boot_time_ms / 1e3

    def pack(self) -> bytes:
        return _RACE.pack(RACE_STATUS_TYPE, self.sim_boot_time_ms, self.race_start_boot_time_ms,
                          self.race_finish_time_ns, self.active_gate_index,
                          self.last_gate_race_time)

    @classmethod
    def unpack(cls, payload: bytes) -> RaceStatus:
        """From an ENCAPSULATED_DATA payload (MAVLink pads it to 253 bytes: the rest is
        ignored)."""
        if len(payload) < _RACE.size:
            raise PacketError(f"race status: {len(payload)} bytes, need {_RACE.size}")
        kind, *values = _RACE.unpack_from(payload)
        if kind != RACE_STATUS_TYPE:
            raise PacketError(f"race status: type byte {kind}, expected {RACE_STATUS_TYPE}")
        return cls(*values)


@dataclass(frozen=True)
class SetState:
    """A teleport request: put the drone in this state (NED world, FRD body, float64)."""

    request_id: int
    seed: int
    position_ned: tuple[float, float, float]
    quaternion_ned: tuple[float, float, float, float]  # (w, x, y, z), body FRD -> NED
    velocity_ned: tuple[float, float, float]
    rates_frd: tuple[float, float, float]

    def pack(self) -> bytes:
        return _SET_STATE.pack(SET_STATE_TYPE, self.request_id, self.seed, *self.position_ned,
                               *self.quaternion_ned, *self.velocity_ned, *self.rates_frd)

    @classmethod
    def unpack(cls, payload: bytes) -> SetState:
        """From an ENCAPSULATED_DATA payload (padding ignored)."""
        if len(payload) < _SET_STATE.size:
            raise PacketError(f"set state: {len(payload)} bytes, need {_SET_STATE.size}")
        kind, request_id, seed, *v = _SET_STATE.unpack_from(payload)
        if kind != SET_STATE_TYPE:
            raise PacketError(f"set state: type byte {kind}, expected {SET_STATE_TYPE}")
        return cls(request_id, seed, tuple(v[0:3]), tuple(v[3:7]),
                   tuple(v[7:10]), tuple(v[10:13]))


@dataclass(frozen=True)
class CameraChunk:
    frame_id: int
    chunk_id: int
    total_chunks: int
    jpeg_size: int
    sim_time_ns: int
    payload: bytes

    def pack(self) -> bytes:
        return _CHUNK.pack(self.frame_id, self.chunk_id, self.total_chunks, self.jpeg_size,
                           len(self.payload), self.sim_time_ns) + self.payload

    @classmethod
    def unpack(cls, packet: bytes) -> CameraChunk:
        if len(packet) < CHUNK_HEADER_SIZE:
            raise PacketError(f"camera chunk: {len(packet)} bytes, shorter than its "
                              f"{CHUNK_HEADER_SIZE}-byte header")
        frame_id, chunk_id, total, jpeg_size, size, sim_time = _CHUNK.unpack_from(packet)
        payload = packet[CHUNK_HEADER_SIZE:]
        if len(payload) != size:
            raise PacketError(f"camera chunk {frame_id}/{chunk_id}: header says {size} "
                              f"payload bytes, the packet has {len(payload)}")
        if total == 0 or chunk_id >= total:
            raise PacketError(f"camera chunk {frame_id}: chunk {chunk_id} of {total}")
        return cls(frame_id, chunk_id, total, jpeg_size, sim_time, payload)


def split_frame(frame_id: int, jpeg: bytes, sim_time_ns: int, chunk_size: int = 1400
                ) -> list[CameraChunk]:
    """A JPEG as the chunks the simulator sends (before it sends each twice)."""
    parts = [jpeg[i:i + chunk_size] for i in range(0, len(jpeg), chunk_size)] or [b""]
    return [CameraChunk(frame_id, k, len(parts), len(jpeg), sim_time_ns, part)
            for k, part in enumerate(parts)]


#: A frame's JPEG may not exceed this (a 640x360 JPEG at quality 100 is about 0.2 MB):
#: a chunk that announces more is refused, so a lying ``jpeg_size`` cannot hold memory.
MAX_FRAME_BYTES = 2_000_000
#: Frames being assembled at once: an older incomplete one is given up (lost) for a new one.
MAX_PENDING_FRAMES = 4
#: A frame id this far below the newest one is a restarted stream (the simulator rebooted,
#: or the 32-bit id wrapped), not a late chunk: the assembler starts afresh.
RESTART_GAP = 256


@dataclass
class _Pending:
    total: int
    jpeg_size: int
    sim_time_ns: int
    parts: dict[int, bytes] = field(default_factory=dict)
    size: int = 0


@dataclass
class FrameAssembler:
    """Reassembles frames from chunks: duplicates dropped, frames completed in any chunk
    order, incomplete frames older than a completed one counted lost.

    Bad input costs the frame it belongs to, never another one and never the memory: a chunk
    whose total count, JPEG size or time disagrees with the frame's first chunk, or whose
    payloads outgrow the announced size, discards that frame (``frames_corrupt``); a JPEG
    size above ``max_frame_bytes`` is refused; at most ``max_pending`` frames are held."""

    max_frame_bytes: int = MAX_FRAME_BYTES
    max_pending: int = MAX_PENDING_FRAMES
    frames_completed: int = 0
    frames_lost: int = 0  # incomplete when a newer frame completed (or evicted)
    frames_corrupt: int = 0  # chunks that contradict each other, or a wrong total size
    duplicates: int = 0
    refused: int = 0  # chunks refused on their own (oversized frame)
    restarts: int = 0
    _pending: dict[int, _Pending] = field(default_factory=dict)
    _newest: int = -1
    _dead: set[int] = field(default_factory=set)  # corrupt frames: their later chunks dropped

    def push(self, chunk: CameraChunk) -> tuple[int, int, bytes] | None:
        """Add a chunk; returns (frame_id, sim_time_ns, jpeg) when it completes a frame."""
        fid = chunk.frame_id
        if self._newest >= 0 and fid + RESTART_GAP < self._newest:
            self._restart()
        if not 0 < chunk.jpeg_size <= self.max_frame_bytes or not chunk.payload \
                or chunk.total_chunks > chunk.jpeg_size:  # each chunk carries a byte at least
            self.refused += 1
            return None
        if fid in self._dead or (fid <= self._newest and fid not in self._pending):
            self.duplicates += 1  # its frame is done, given up or corrupt
            return None
        frame = self._pending.get(fid)
        if frame is None:
            if len(self._pending) >= self.max_pending:  # the oldest incomplete one goes
                del self._pending[min(self._pending)]
                self.frames_lost += 1
            frame = self._pending[fid] = _Pending(chunk.total_chunks, chunk.jpeg_size,
                                                  chunk.sim_time_ns)
        if (chunk.total_chunks, chunk.jpeg_size, chunk.sim_time_ns) != (
                frame.total, frame.jpeg_size, frame.sim_time_ns):
            return self._corrupt(fid)
        if chunk.chunk_id in frame.parts:
            self.duplicates += 1
            return None
        frame.parts[chunk.chunk_id] = chunk.payload
        frame.size += len(chunk.payload)
        if frame.size > frame.jpeg_size:
            return self._corrupt(fid)
        if len(frame.parts) < frame.total:
            return None
        del self._pending[fid]
        if frame.size != frame.jpeg_size:
            self.frames_corrupt += 1
            return None
        jpeg = b"".join(frame.parts[k] for k in range(frame.total))
        older = [f for f in self._pending if f < fid]
        for f in older:
            del self._pending[f]
        self.frames_lost += len(older)
        self._newest = max(self._newest, fid)
        self._dead = {f for f in self._dead if f > self._newest - RESTART_GAP}
        self.frames_completed += 1
        return fid, frame.sim_time_ns, jpeg

    def _corrupt(self, fid: int) -> None:
        del self._pending[fid]
        self._dead.add(fid)
        if len(self._dead) > 4 * self.max_pending:
            self._dead.discard(min(self._dead))
        self.frames_corrupt += 1
        return None

    def _restart(self) -> None:
        self.frames_lost += len(self._pending)
        self._pending.clear()
        self._dead.clear()
        self._newest = -1
        self.restarts += 1
