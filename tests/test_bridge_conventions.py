"""The client's reading of the simulator's conventions, message by message: its own
address refused as a listen port, a standard answer to the session probe, ODOMETRY's
velocity frame, track-info packets."""

from __future__ import annotations

import time

import numpy as np
import pytest
from bridge_peers import running_server

from icarus import make_env
from icarus.bridge.client import MavlinkOptions, PeerLink
from icarus.bridge.codecs import TRACK_INFO_TYPE
from icarus.bridge.link import mavlink
from icarus.drone import resolve_drone
from icarus.errors import IcarusUserError


def test_listening_on_the_simulators_own_address_is_refused_in_one_line():
    with pytest.raises(IcarusUserError, match="would hear its own messages") as caught:
        make_env("mavlink", backend_options={"address": "udp:127.0.0.1:14560",
                                             "listen": "udp:0.0.0.0:14560"})
    assert "\n" not in str(caught.value).strip()
    with pytest.raises(IcarusUserError, match="ephemeral port"):
        make_env("mavlink", backend_options={"listen": "udp:127.0.0.1:0"})


def test_a_standard_answer_to_the_session_probe_means_wall_clock():
    """The strict server in real time answers ICARUS's session command as a PX4 would
    (UNSUPPORTED): auto flies it on the wall clock, lockstep=true says why it cannot."""
    drone = resolve_drone("racer")
    with running_server(strict=True, settle_time=0.2, countdown=0.1) as (_, where):
        link = PeerLink(MavlinkOptions(**where), drone, 50)
        try:
            assert not link.lockstep and not link.session and not link.teleport
        finally:
            link.close()
        with pytest.raises(IcarusUserError, match=r"not an ICARUS sim-server \(result 3.*"
                                                  "lockstep=false"):
            PeerLink(MavlinkOptions(**where, lockstep=True), drone, 50)


def test_odometry_velocity_follows_its_child_frame_and_track_info_is_ignored():
    with running_server(lockstep=True) as (_, where):
        link = PeerLink(MavlinkOptions(**where, lockstep=True), resolve_drone("racer"), 50)
        try:
            yaw90 = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # NED: facing east
            nan21 = [float("nan")] + [0.0] * 20
            for frame, expected in ((mavlink.MAV_FRAME_BODY_FRD, [0.0, -1.0, 0.0]),
                                    (mavlink.MAV_FRAME_LOCAL_NED, [1.0, 0.0, 0.0])):
                link._dispatch(mavlink.MAVLink_odometry_message(
                    1, mavlink.MAV_FRAME_LOCAL_NED, frame, 0, 0, -1, yaw90, 1.0, 0, 0,
                    0, 0, 0, nan21, nan21), time.monotonic())
                # FRD forward facing east is ICARUS -y; NED north is ICARUS +x
                np.testing.assert_allclose(link.pose.velocity, expected, atol=1e-9)
            race = link.race
            track_info = [TRACK_INFO_TYPE, 0, 0, 3] + [7] * 249
            link._dispatch(mavlink.MAVLink_encapsulated_data_message(1, track_info),
                           time.monotonic())
            assert link.race is race and link.stats.bad_packets == 0
        finally:
            link.close()
