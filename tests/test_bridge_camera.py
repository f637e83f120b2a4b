"""The camera over the bridge: the client reassembles, decodes and detects the simulator's
frame stream (bad chunks cost their frame only, floods stay bounded), sim-server streams
rendered frames with the pose off at the camera rate, and a deployable pilot flies on the
frames and the IMU alone (no pose message at all)."""

from __future__ import annotations

import random
import socket
import threading
import time

import numpy as np
import pytest

from icarus.bridge.camera import FrameReceiver
from icarus.bridge.codecs import MAX_PENDING_FRAMES, CameraChunk, split_frame
from icarus.camera import CameraConfig

pytest.importorskip("cv2")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def gate_image(shift: int = 0) -> np.ndarray:
    """A dark 640x360 frame with one orange gate seen head-on, ``shift`` px right."""
    image = np.full((360, 640, 3), (10, 10, 14), np.uint8)
    u, v, inner, outer = 320 + shift, 170, 40, 48
    image[v - outer:v + outer, u - outer:u + outer] = (255, 90, 0)
    image[v - inner:v + inner, u - inner:u + inner] = (10, 10, 14)
    return image


@pytest.fixture(scope="module")
def jpegs() -> list[bytes]:
    from icarus.camera.render import encode_jpeg

    return [encode_jpeg(gate_image(8 * k), 80) for k in range(6)]


def receiver() -> FrameReceiver:
    return FrameReceiver(("127.0.0.1", 0), CameraConfig())


def packets(frame_id: int, jpeg: bytes, chunk: int = 1000) -> list[bytes]:
    return [c.pack() for c in split_frame(frame_id, jpeg, frame_id * 33_333_333, chunk)]


def test_frames_reassemble_doubled_and_reordered_and_give_the_gate_corners(jpegs):
    rx = receiver()
    rng = random.Random(0)
    got = []
    for f, jpeg in enumerate(jpegs, start=1):
        datagrams = [p for p in packets(f, jpeg) for _ in range(2)]  # every packet twice
        rng.shuffle(datagrams)
        assert len(datagrams) >= 4
        got.append(rx.feed(datagrams))
    rx.close()
    assert [g.frame_id for g in got] == [1, 2, 3, 4, 5, 6]
    corners = got[0].features[0]
    assert corners[:, 2].all()  # the gate found, all four corners visible
    # top-left corner of a 80 px opening centred at (320, 170): u_n = (280 - 320) / 320
    assert corners[0, :2] == pytest.approx([-40 / 320, -50 / 180], abs=0.01)
    assert got[5].features[0, 0, 0] - corners[0, 0] == pytest.approx(40 / 320, abs=0.01)
    # no MAVLink clock to compare with: on the stream's own clock, mapped to the local one
    assert not got[2].on_peer_clock and got[2].capture <= time.monotonic()
    on_peer = FrameReceiver(("127.0.0.1", 0), CameraConfig(), peer_now=lambda t: 0.12)
    frame = on_peer.feed(packets(3, jpegs[3]))
    on_peer.close()
    assert frame.on_peer_clock and frame.capture == pytest.approx(0.1)  # sim_time_ns
    assert rx.figures()["frame_loss"] == 0.0 and rx.stats.datagrams == 2 * sum(
        len(packets(f, j)) for f, j in enumerate(jpegs, start=1))


def test_a_lost_or_lying_chunk_costs_its_frame_only(jpegs):
    rx = receiver()
    ok = lambda f: rx.feed(packets(f, jpegs[f % 6]))  # noqa: E731
    assert ok(1).frame_id == 1
    assert rx.feed(packets(2, jpegs[2])[1:]) is None  # a lost chunk: frame 2 incomplete
    assert ok(3).frame_id == 3
    # a lying chunk count: the frame's first chunk says 3 chunks, another says 9
    lying = [CameraChunk.unpack(p) for p in packets(4, jpegs[4])]
    bad = CameraChunk(4, 1, 9, lying[1].jpeg_size, lying[1].sim_time_ns, lying[1].payload)
    assert rx.feed([lying[0].pack(), bad.pack(), *[c.pack() for c in lying[2:]]]) is None
    assert ok(5).frame_id == 5
    # a lying JPEG size (larger than the chunks carry): the whole frame is short of it
    chunks = [CameraChunk.unpack(p) for p in packets(6, jpegs[0])]
    grown = [CameraChunk(c.frame_id, c.chunk_id, c.total_chunks, c.jpeg_size + 500,
                         c.sim_time_ns, c.payload).pack() for c in chunks]
    assert rx.feed(grown) is None
    # a lying payload size: the datagram is refused, its frame incomplete
    first = bytearray(packets(7, jpegs[1])[0])
    first[12:16] = (len(first) - 24 + 7).to_bytes(4, "little")  # payload_size
    assert rx.feed([bytes(first), *packets(7, jpegs[1])[1:]]) is None
    # valid chunks that are not a JPEG: counted, dropped
    assert rx.feed(packets(8, b"\x00garbage" * 300)) is None
    assert ok(9).frame_id == 9
    figures = rx.figures()
    rx.close()
    assert [figures[k] for k in ("frames_detected", "frames_in_span", "bad_chunks",
                                 "frames_corrupt", "frames_undecodable")] == [4, 9, 1, 2, 1]
    assert figures["frame_loss"] == pytest.approx(5 / 9)


def test_floods_stay_bounded_and_a_restarted_stream_is_read_again(jpegs):
    rx = receiver()
    flood = [CameraChunk(f, 0, 60_000, 1_900_000, 0, b"x" * 30).pack()
             for f in range(10, 5010)]  # frames that will never complete
    flood += [CameraChunk(1, 0, 2, 10**9, 0, b"y").pack()] * 100  # oversized
    flood += [b"\x01" * n for n in range(50)]  # not chunks at all
    started = time.monotonic()
    assert rx.feed(flood) is None
    assert time.monotonic() - started < 2.0
    assert len(rx.assembler._pending) <= MAX_PENDING_FRAMES
    assert rx.assembler.refused == 100 and rx.stats.bad_chunks == 50
    assert rx.feed(packets(5011, jpegs[0])).frame_id == 5011
    # the simulator restarts its frame ids: not mistaken for late chunks of old frames
    assert rx.feed(packets(1, jpegs[1])).frame_id == 1
    assert rx.assembler.restarts == 1
    rx.close()


def test_the_receiver_thread_reads_the_camera_port(jpegs):
    rx = receiver().start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for f, jpeg in enumerate(jpegs[:3], start=1):
            for p in packets(f, jpeg):
                tx.sendto(p, rx.address)
        end = time.monotonic() + 2.0
        while (rx.frame() is None or rx.frame().frame_id < 3) and time.monotonic() < end:
            time.sleep(0.01)
    rx.close()
    assert rx.frame().frame_id == 3 and rx.stats.detected >= 1


def test_a_busy_camera_port_is_one_line():
    from icarus.errors import IcarusUserError

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        with pytest.raises(IcarusUserError, match="camera_listen"):
            FrameReceiver(taken.getsockname(), CameraConfig())


def test_sim_server_streams_rendered_frames_with_the_pose_off_at_the_camera_rate():
    from icarus.bridge.link import MavlinkSocket
    from icarus.bridge.server import ServerConfig, SimServer

    client, camera = free_port(), free_port()
    mav = MavlinkSocket(("127.0.0.1", client))
    rx = FrameReceiver(("127.0.0.1", camera), CameraConfig())
    server = SimServer(ServerConfig(port=0, client_port=client, camera_port=camera,
                                    camera="render", pose=False, duration=2.0))
    thread = threading.Thread(target=server.serve)
    thread.start()
    kinds: set[str] = set()
    stamps: list[float] = []
    while thread.is_alive():
        kinds |= {r.message.get_type() for r in mav.receive(0.01)}
        rx.poll(0.0)
        frame = rx.frame()
        if frame is not None and (not stamps or frame.sim_time_ns != stamps[-1]):
            stamps.append(frame.sim_time_ns)
    thread.join()
    mav.close()
    rx.close()
    assert "HIGHRES_IMU" in kinds and not kinds & {"ATTITUDE", "LOCAL_POSITION_NED",
                                                   "ODOMETRY"}
    sent = server.frame_id
    assert sent >= 20, f"{sent} frames in 2 s"  # 30 Hz, less what renders too slowly drop
    # capture times are the simulated clock at 30 Hz: whole multiples of a frame interval
    gaps = np.diff(stamps) / 1e9
    assert len(stamps) >= 10 and (gaps > 0).all()
    assert np.round(gaps * 30) == pytest.approx(gaps * 30, abs=0.07)  # to a 2 ms tick
    assert rx.frame().features[0, :, 2].all()  # the first gate ahead, its corners found


def test_a_deployable_pilot_flies_on_the_frames_and_the_imu_with_no_pose():
    from icarus.bridge.runner import fly
    from icarus.bridge.server import ServerConfig, SimServer

    client, camera = free_port(), free_port()
    server = SimServer(ServerConfig(port=0, client_port=client, camera_port=camera,
                                    camera="render", pose=False, duration=8.0))
    thread = threading.Thread(target=server.serve)
    thread.start()
    try:
        report = fly(f"udp:127.0.0.1:{server.address[1]}", "straight-3-deployable",
                     episode_time=1.5, say=lambda line: None, backend_options={
                         "listen": f"udp:127.0.0.1:{client}",
                         "camera_listen": f"udp:127.0.0.1:{camera}"})
    finally:
        server.stop()
        thread.join()
    cam = report["camera"]
    assert report["pose_free"] and report["failsafe"] is None
    assert report["gates_passed_peer"] is not None  # the race status, not the env, counts
    assert cam["frames_acted_on"] >= 10 and cam["frame_loss"] < 0.5
    assert cam["clock"] == "mavlink"  # the frames' capture times on the simulator's clock
    assert 0 < cam["capture_to_command_ms"]["p50"] < 500
    assert server.frame_id >= cam["frames_detected"]
