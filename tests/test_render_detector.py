"""Rendered frames show the gates where the camera model projects them, and the detector
turns frames (clean and JPEG) back into the deployable observation's corner features."""

from __future__ import annotations

import numpy as np
import pytest

import icarus
from icarus.bridge.server import ServerConfig, World
from icarus.camera import CameraConfig, corner_features, project
from icarus.camera.detector import (
    DetectorConfig,
    GateDetector,
    GateTracker,
    find_gates,
    select_gates,
)
from icarus.camera.render import CourseRenderer, _gl_context, decode_jpeg, encode_jpeg
from icarus.errors import IcarusUserError
from icarus.observation import DEPLOYABLE_LAYOUT
from icarus.state import euler_to_quat, quat_to_rotmat
from icarus.tracks import Gate, get_track

CAM = CameraConfig()
LEVEL = euler_to_quat(np.zeros((1, 3)))[0]


def _truth(gates, position, quaternion):
    """(G, 4, 3) camera.py features of the gates' inner corners from a pose."""
    rotmat = quat_to_rotmat(np.asarray(quaternion)[None])[0]
    body = (np.stack([g.corners() for g in gates]) - position) @ rotmat
    return corner_features(body, CAM)


def _pixel_error(features, truth):
    scale = np.array([CAM.cx, CAM.cy])
    return np.linalg.norm((features[..., :2] - truth[..., :2]) * scale, axis=-1)


def _is_orange(rgb):
    r, g, b = (int(v) for v in rgb)
    return r > 200 and 80 < g < 190 and b < 80


@pytest.fixture(scope="module")
def straight():
    track = get_track("straight-3")
    renderer = CourseRenderer(track, CAM)
    yield track, renderer
    renderer.close()


def test_a_gate_straight_ahead_renders_orange_where_it_projects(straight):
    track, renderer = straight
    start = np.asarray(track.start_position)
    image = renderer(start, LEVEL)
    assert image.shape == (360, 640, 3) and image.dtype == np.uint8
    gate = track.gates[0]  # 5 m straight ahead, 1 m opening, 0.1 m frame
    rotmat = quat_to_rotmat(LEVEL[None])[0]
    # the middle of the frame's top bar and of its left bar, and the opening's centre
    up, lat = gate.axes[2], gate.axes[1]
    band = (gate.size + gate.frame_width) / 2
    points = np.stack([gate.position + band * up, gate.position + band * lat,
                       np.asarray(gate.position)])
    uv, inside = project((points - start) @ rotmat, CAM)
    assert inside.all()
    # straight ahead at the camera's height: below the centre by fy tan(20 deg) = 116 px
    assert uv[2] == pytest.approx([320.0, 180.0 + 320.0 * np.tan(np.radians(20.0))], abs=0.5)
    top, left, centre = (image[int(v), int(u)] for u, v in uv)
    assert _is_orange(top) and _is_orange(left)
    assert centre.max() < 60  # the opening shows the dark world behind (gate 1 is smaller)
    assert image[20, 320].max() < 30  # the sky above is dark


@pytest.mark.parametrize("jpeg", [False, True])
def test_corners_match_the_projection_on_clean_and_jpeg_frames(jpeg):
    gates = [Gate(position=(7.0, 1.0, 2.5), yaw=0.3, size=1.5, frame_width=0.6)]
    renderer = CourseRenderer(gates, CAM)
    detector = GateDetector(CAM)
    for pos, rpy in (((0.0, 0.0, 2.0), (0.0, 0.1, 0.1)), ((2.0, -1.5, 3.0), (0.2, 0.25, 0.5)),
                     ((-3.0, 2.5, 1.5), (-0.15, 0.0, -0.2))):
        q = euler_to_quat(np.array([rpy]))[0]
        image = renderer(np.array(pos), q)
        if jpeg:
            image = decode_jpeg(encode_jpeg(image, quality=80))
        truth = _truth(gates, np.array(pos), q)[0]
        assert truth[:, 2].all(), "the test pose should see the whole opening"
        features = detector(image)
        assert features[0, :, 2].all() and not features[1, :, 2].any()
        assert _pixel_error(features[0], truth).max() < (2.5 if jpeg else 1.5)
    renderer.close()


def test_the_order_of_corners_is_the_deployable_observations(straight):
    """The env's own deployable observation at the start pose, against the detector's."""
    track, renderer = straight
    env = icarus.make_env("mujoco", track, num_envs=1, seed=0, observation="deployable",
                          start_position_noise=0.0, start_yaw_noise=0.0)
    obs, _ = env.reset()
    env.close()
    L = DEPLOYABLE_LAYOUT
    expected = np.stack([obs[0, L["gate0_corners"]], obs[0, L["gate1_corners"]]]).reshape(
        2, 4, 3)
    start = np.asarray(track.start_position)
    np.testing.assert_allclose(expected, _truth(track.gates[:2], start, LEVEL), atol=1e-5)
    features = GateDetector(CAM, DetectorConfig(gate_size=1.0))(
        decode_jpeg(encode_jpeg(renderer(start, LEVEL), 80)))
    assert features[..., 2].all()
    assert _pixel_error(features, expected).max() < 2.0  # corner by corner, in order


def test_a_rolled_gate_seen_from_a_banked_drone_keeps_its_corner_order():
    gates = [Gate(position=(6.0, 0.0, 3.0), roll=0.45, pitch=-0.2, size=1.2, frame_width=0.3)]
    renderer = CourseRenderer(gates, CAM)
    q = euler_to_quat(np.array([[-0.3, 0.3, 0.0]]))[0]
    pos = np.array([0.0, 0.0, 2.0])
    truth = _truth(gates, pos, q)[0]
    features = GateDetector(CAM, DetectorConfig(gate_size=1.2))(renderer(pos, q))
    renderer.close()
    assert truth[:, 2].all() and features[0, :, 2].all()
    assert _pixel_error(features[0], truth).max() < 1.5


def test_a_gate_behind_or_out_of_view_gives_no_detection():
    gates = [Gate(position=(-6.0, 0.0, 2.0), size=1.5, frame_width=0.6)]
    renderer = CourseRenderer(gates, CAM)
    pos = np.array([0.0, 0.0, 2.0])
    for yaw in (0.0, 1.4):  # behind the camera; beside it, out of the 90 degree view
        q = euler_to_quat(np.array([[0.0, 0.0, yaw]]))[0]
        assert not _truth(gates, pos, q)[..., 2].any()
        image = renderer(pos, q)
        assert not find_gates(image, CAM)
        assert not GateDetector(CAM)(image).any()
    # turned round, the same gate is found: the camera looked away, nothing was broken
    # (its frame, 0.6 m wide, is cut by the image border: the detector knows the frames)
    turned = euler_to_quat(np.array([[0.0, 0.0, np.pi]]))[0]
    known = DetectorConfig(frame_ratio=(1.5 + 2 * 0.6) / 1.5)
    assert GateDetector(CAM, known)(renderer(pos, turned))[0, :, 2].all()
    renderer.close()


def test_the_prior_picks_its_gate_and_the_size_rule_the_nearest():
    near = Gate(position=(5.0, 1.5, 2.0), size=1.0, frame_width=0.2)
    far = Gate(position=(12.0, -2.5, 2.5), size=1.0, frame_width=0.2)
    renderer = CourseRenderer([near, far], CAM)
    pos = np.array([0.0, 0.0, 2.0])
    image = renderer(pos, LEVEL)
    renderer.close()
    truth = _truth([near, far], pos, LEVEL)
    assert truth[..., 2].all()
    by_size = select_gates(find_gates(image, CAM), CAM)
    assert _pixel_error(by_size, truth).max() < 1.5  # near is the target, far the next
    # a prior that says the far gate is the target (shifted 10 px): it wins, and the next
    # slot, with no prior, takes the remaining gate
    prior = np.zeros((2, 4, 3))
    prior[0] = truth[1]
    prior[0, :, 0] += 10.0 / CAM.cx
    chosen = select_gates(find_gates(image, CAM), CAM, prior)
    assert _pixel_error(chosen[0], truth[1]).max() < 1.5
    assert _pixel_error(chosen[1], truth[0]).max() < 1.5
    # the tracker hands the next gate to the target slot when the active gate advances
    tracker = GateTracker(GateDetector(CAM))
    tracker(image, active_gate=0)
    advanced = tracker(image, active_gate=1)
    assert _pixel_error(advanced[0], truth[1]).max() < 1.5


def test_bad_input_gets_a_one_line_error(straight):
    _, renderer = straight
    detector = GateDetector(CAM)
    cases = [
        (np.zeros((360, 640), np.uint8), "shape (360, 640)"),
        (np.zeros((0, 0, 3), np.uint8), "shape (0, 0, 3)"),
        (np.zeros((100, 200, 3), np.uint8), "200x100 px"),
        (np.zeros((360, 640, 3), np.float32), "dtype float32"),
        ([[1, 2, 3]], "shape None"),
    ]
    for image, words in cases:
        with pytest.raises(IcarusUserError, match=words.replace("(", r"\(").replace(")", r"\)")):
            detector(image)
    with pytest.raises(IcarusUserError, match="not a JPEG"):
        decode_jpeg(b"")
    with pytest.raises(IcarusUserError, match="prior of shape"):
        detector(np.zeros((360, 640, 3), np.uint8), prior=np.zeros((4, 3)))
    with pytest.raises(IcarusUserError, match="set fx = fy"):
        CourseRenderer([Gate(position=(5.0, 0.0, 2.0))], CameraConfig(fy=300.0))
    with pytest.raises(IcarusUserError, match="quaternion"):
        renderer(np.zeros(3), np.zeros(4))


def test_an_unknown_gl_platform_is_a_one_line_error(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    with pytest.raises(IcarusUserError, match="MUJOCO_GL='bogus'.*egl"):
        _gl_context(16, 16)


def test_the_sim_server_camera_streams_the_rendered_course():
    world = World(ServerConfig(camera="render", track="straight-3"))
    image = decode_jpeg(world.render())
    truth = _truth(world.env.track.gates[:2], world.state.position[0],
                   world.state.quaternion[0])
    features = GateDetector(CAM, DetectorConfig(gate_size=1.0))(image)
    assert features[..., 2].all() and _pixel_error(features, truth).max() < 2.5
    blank = decode_jpeg(World(ServerConfig(camera="blank")).render())
    assert blank.shape == (360, 640, 3) and blank.max() < 40


def test_an_env_with_frames_as_its_camera_reads_the_corners_the_model_projects():
    """[env.camera] source = "frames": each frame the env captures is rendered, JPEG-coded
    and detected (icarus.vision); flown straight at a gate the corners are those of the
    camera model to a few pixels, at the camera's rate, and a cut near gate reads invisible
    with the corners in view rather than another gate's."""
    from icarus.tracks import Track

    track = Track(gates=[Gate(position=(10.0, 0.0, 1.6)), Gate(position=(18.0, 0.0, 1.6))],
                  start_position=(0.0, 0.0, 1.5), arena_min=(-5, -5, 0), arena_max=(30, 5, 6))
    kw = dict(num_envs=2, seed=0, observation="deployable", start_position_noise=0.0,
              start_yaw_noise=0.0)
    frames = icarus.make_env("mujoco", track, camera={"source": "frames"}, **kw)
    model = icarus.make_env("mujoco", track, **kw)
    a, b = frames.reset(seed=0)[0], model.reset(seed=0)[0]
    hover = np.zeros((2, 4), dtype=np.float32)
    hover[:, 0] = 2 * 9.81 / frames.drone.max_collective_accel - 1
    g0 = DEPLOYABLE_LAYOUT["gate0_corners"]
    for _ in range(6):
        corners_a, corners_b = a[:, g0].reshape(2, 4, 3), b[:, g0].reshape(2, 4, 3)
        assert (corners_a[..., 2] == corners_b[..., 2]).all() and corners_b[..., 2].all()
        assert _pixel_error(corners_a, corners_b).max() < 2.5
        a, b = frames.step(hover)[0], model.step(hover)[0]
    assert frames.observer.frame_source.frames == 2 * 4  # 30 fps of 50 Hz: steps 0, 2, 4, 5
    frames.close()

    near = icarus.make_env("mujoco", "circle-8", camera={"source": "frames"}, **kw)
    obs = near.reset(seed=0)[0]
    cut = icarus.make_env("mujoco", "circle-8", **kw).reset(seed=0)[0]
    # the first gate is 2.5 m ahead and cut by the image's bottom edge (a far gate's frame
    # merges with its left side in the image): its top corners are in view, the bottom ones
    # are not; the detector reports the near gate's two corners, not the far gate's four
    truth = cut[0, g0].reshape(4, 3)
    seen = obs[0, g0].reshape(4, 3)
    assert truth[:, 2].tolist() == [1, 1, 0, 0] and seen[:, 2].tolist() == [1, 1, 0, 0]
    assert _pixel_error(seen[:2], truth[:2]).max() < 4.0
    near.close()
