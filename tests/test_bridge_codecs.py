"""The competition simulator's own packets: race status and camera chunks round-trip;
duplicates, reordering and losses are handled and counted."""

from __future__ import annotations

import random

import pytest

from icarus.bridge.codecs import (
    CHUNK_HEADER_SIZE,
    CameraChunk,
    FrameAssembler,
    PacketError,
    RaceStatus,
    split_frame,
)


def test_race_status_round_trips_with_mavlink_padding():
    status = RaceStatus(123_456, 120_000, -1, 7, 3_500_000_000)
    payload = status.pack()
    assert len(payload) == 1 + 8 + 8 + 8 + 4 + 8 and payload[0] == 1
    padded = payload + bytes(253 - len(payload))  # ENCAPSULATED_DATA carries 253 bytes
    assert RaceStatus.unpack(padded) == status and not status.finished
    assert RaceStatus(1, 0, 42, 17, 9).finished
    with pytest.raises(PacketError, match="type byte 2"):
        RaceStatus.unpack(bytes([2]) + payload[1:])
    with pytest.raises(PacketError, match="10 bytes"):
        RaceStatus.unpack(payload[:10])


def test_camera_chunks_round_trip_and_check_their_sizes():
    chunk = CameraChunk(5, 1, 3, 4000, 987_654_321, b"\xff\xd8" * 100)
    packet = chunk.pack()
    assert len(packet) == CHUNK_HEADER_SIZE + 200 and CHUNK_HEADER_SIZE == 24
    assert CameraChunk.unpack(packet) == chunk
    with pytest.raises(PacketError, match="200 payload bytes"):
        CameraChunk.unpack(packet[:-1])
    with pytest.raises(PacketError, match="header"):
        CameraChunk.unpack(packet[:10])


def test_frames_reassemble_from_doubled_shuffled_chunks_and_count_losses():
    rng = random.Random(0)
    frames = {f: bytes(rng.getrandbits(8) for _ in range(rng.randint(3000, 9000)))
              for f in range(12)}
    packets = []
    for f, jpeg in frames.items():
        chunks = [c.pack() for c in split_frame(f, jpeg, 1_000_000 * f)]
        if f == 4:
            chunks = chunks[1:]  # a lost chunk: frame 4 never completes
        doubled = [p for c in chunks for p in (c, c)]  # every packet twice
        rng.shuffle(doubled)  # and out of order within the frame
        packets += doubled
    assembler = FrameAssembler()
    done = [got for p in packets if (got := assembler.push(CameraChunk.unpack(p)))]
    assert [f for f, _, _ in done] == [f for f in frames if f != 4]
    assert all(jpeg == frames[f] and t == 1_000_000 * f for f, t, jpeg in done)
    assert assembler.frames_completed == 11 and assembler.frames_lost == 1
    assert assembler.duplicates == sum(len(split_frame(f, j, 0)) for f, j in frames.items()) - 1
