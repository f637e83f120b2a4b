"""Offscreen camera frames of a course: gates as bright orange frames on a dark ground.

What the competition's camera shows in its dark hangar (docs/vision.md), rendered with
MuJoCo from a render-only model of the track: each gate's frame is the ring between its
inner opening (``size``) and its outer edge (``size + 2 frame_width``), ``depth`` thick
about the gate's plane, with the gate's full orientation (yaw, pitch, roll), in an
emissive orange; the ground is a dark grey plane, the sky black. The camera is the
deployable observation's (``icarus.camera.model.CameraConfig``): at the drone's centre, looking
along body +x tilted up by ``tilt_deg`` about body y, its vertical field of view
``2 atan(cy / fy)`` (MuJoCo's ``fovy``) and the aspect of ``width / height``, so a world
point lands on the pixel ``icarus.camera.model.project`` gives it (to a fraction of a pixel:
tested). MuJoCo's pinhole is centred and square, so the renderer takes cameras with
``fx = fy`` and the principal point at the image centre.

OpenGL comes from ``MUJOCO_GL`` (``egl`` when unset: headless, llvmpipe on a machine
without a GPU; ``osmesa`` and ``glfw`` also work); a machine without one gets a one-line
error. ``encode_jpeg`` / ``decode_jpeg`` are the camera stream's JPEG (OpenCV).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from ..errors import IcarusUserError
from ..state import quat_to_rotmat
from ..tracks.model import Gate, Track
from .model import CameraConfig, body_to_optical

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco picks its OpenGL platform

GATE_RGB = (1.0, 0.42, 0.08)  # the competition's glowing orange
GROUND_RGB = (0.10, 0.10, 0.11)
DEFAULT_DEPTH = 0.05  # m: the frame's thickness along the passage direction


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context of the platform ``MUJOCO_GL`` names (default egl)."""
    platform = os.environ.get("MUJOCO_GL", "egl").lower().strip()
    try:
        if platform == "egl":
            from mujoco.egl import GLContext
        elif platform == "osmesa":
            from mujoco.osmesa import GLContext
        elif platform in ("glfw", "glx", ""):
            from mujoco.glfw import GLContext
        else:
            raise IcarusUserError(
                f"MUJOCO_GL={platform!r}: the renderer needs egl, osmesa or glfw; "
                "set MUJOCO_GL=egl for headless rendering")
        context = GLContext(width, height)
        context.make_current()
    except IcarusUserError:
        raise
    except Exception as exc:  # noqa: BLE001 - any platform failure reads the same to a user
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise IcarusUserError(
            f"no OpenGL platform for offscreen rendering (MUJOCO_GL={platform}: {reason}); "
            "install EGL (apt: libegl1) or OSMesa (libosmesa6) and set MUJOCO_GL=egl or "
            "osmesa") from None
    return context


def check_renderable(camera: CameraConfig) -> None:
    """One-line error unless MuJoCo's centred square pinhole can be ``camera``."""
    if abs(camera.fx - camera.fy) > 1e-6 * camera.fx:
        raise IcarusUserError(
            f"camera fx = {camera.fx:g}, fy = {camera.fy:g}: the renderer needs square pixels; "
            "set fx = fy")
    for name, value, size in (("cx", camera.cx, camera.width), ("cy", camera.cy, camera.height)):
        if abs(value - size / 2) > 1e-6 * size:
            raise IcarusUserError(
                f"camera {name} = {value:g}: the renderer needs the principal point at the "
                f"image centre; set {name} = {size / 2:g}")


def _quat(axes_columns: np.ndarray) -> str:
    """MJCF quaternion (w x y z) of the rotation whose columns are ``axes_columns``."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes_columns).reshape(-1))
    return " ".join(f"{v:.9f}" for v in quat)


def gate_geoms(gate: Gate, depth: float = DEFAULT_DEPTH) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four bars of ``gate``'s frame as (centre (3,), half sizes (3,)) in the gate's
    frame (x: passage direction, y: lateral, z: up); top and bottom bars span the outer
    width, the side bars the opening."""
    h, w = gate.size / 2, gate.frame_width
    mid = h + w / 2
    bars = [((0.0, 0.0, mid), (depth / 2, h + w, w / 2)),
            ((0.0, 0.0, -mid), (depth / 2, h + w, w / 2)),
            ((0.0, mid, 0.0), (depth / 2, w / 2, h)),
            ((0.0, -mid, 0.0), (depth / 2, w / 2, h))]
    return [(np.array(c), np.array(s)) for c, s in bars]


def course_mjcf(gates: Sequence[Gate], camera: CameraConfig, depth: float = DEFAULT_DEPTH,
                ground_half: float = 200.0) -> str:
    """MJCF of a render-only world: the gates' frames, the ground and one camera."""
    fovy = math.degrees(2.0 * math.atan(camera.cy / camera.fy))
    rgb = " ".join(f"{v:g}" for v in GATE_RGB)
    bodies = []
    for i, gate in enumerate(gates):
        bars = "".join(
            f'<geom type="box" pos="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}" '
            f'size="{s[0]:.6f} {s[1]:.6f} {s[2]:.6f}" material="gate"/>'
            for c, s in gate_geoms(gate, depth))
        p = gate.position
        bodies.append(f'<body name="gate{i}" pos="{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" '
                      f'quat="{_quat(gate.axes.T)}">{bars}</body>')
    ground = " ".join(f"{v:g}" for v in GROUND_RGB)
    return (
        '<mujoco model="icarus-render">'
        '<statistic extent="1" center="0 0 0"/>'
        f'<visual><global offwidth="{camera.width}" offheight="{camera.height}"/>'
        '<map znear="0.05" zfar="500"/><quality shadowsize="0"/>'
        '<headlight ambient="0.15 0.15 0.15" diffuse="0.25 0.25 0.25" specular="0 0 0"/>'
        '</visual>'
        f'<asset><material name="gate" rgba="{rgb} 1" emission="1" specular="0" '
        'shininess="0" reflectance="0"/>'
        f'<material name="ground" rgba="{ground} 1" specular="0" reflectance="0"/></asset>'
        '<worldbody>'
        f'<geom name="ground" type="plane" size="{ground_half:g} {ground_half:g} 1" '
        'material="ground" contype="0" conaffinity="0"/>'
        f'{"".join(bodies)}'
        f'<camera name="eye" pos="0 0 1" fovy="{fovy:.9f}"/>'
        '</worldbody></mujoco>'
    )


def camera_axes(quaternion: np.ndarray, camera: CameraConfig) -> np.ndarray:
    """(3, 3) MuJoCo camera axes (columns: right, up, backward) in the world of a drone
    with ``quaternion`` (w, x, y, z, body to world)."""
    rotmat = quat_to_rotmat(np.asarray(quaternion, dtype=np.float64).reshape(1, 4))[0]
    right, down, forward = body_to_optical(camera.tilt_deg)
    return rotmat @ np.stack([right, -down, -forward], axis=1)


class CourseRenderer:
    """Frames of a course from a drone's camera: ``renderer(position, quaternion)``.

    One render-only MuJoCo model and one offscreen OpenGL context per renderer; call it
    from the thread that made it (OpenGL contexts belong to a thread).
    """

    def __init__(self, track: Track | Sequence[Gate], camera: CameraConfig | None = None,
                 depth: float = DEFAULT_DEPTH):
        import mujoco

        self.camera = camera or CameraConfig()
        check_renderable(self.camera)
        if not depth > 0:
            raise IcarusUserError(f"depth {depth!r}: give the frame thickness in m, above 0")
        gates = list(track.gates if isinstance(track, Track) else track)
        self.gates = gates
        self.model = mujoco.MjModel.from_xml_string(course_mjcf(gates, self.camera, depth))
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        w, h = self.camera.width, self.camera.height
        self._context = _gl_context(w, h)
        self._scene = mujoco.MjvScene(self.model, maxgeom=8 * len(gates) + 16)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG):
            self._scene.flags[flag] = False
        self._mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._viewport = mujoco.MjrRect(0, 0, w, h)
        self._option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = 0
        self._pixels = np.empty((h, w, 3), dtype=np.uint8)

    def __call__(self, position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        """(H, W, 3) RGB uint8 frame seen from a drone at ``position`` (3,) m, world, with
        attitude ``quaternion`` (4,) (w, x, y, z), body to world."""
        import mujoco

        position = np.asarray(position, dtype=np.float64).reshape(-1)
        quaternion = np.asarray(quaternion, dtype=np.float64).reshape(-1)
        if position.shape != (3,) or quaternion.shape != (4,) or not (
                np.isfinite(position).all() and np.isfinite(quaternion).all()):
            raise IcarusUserError(
                f"render: position {position.tolist()} and quaternion {quaternion.tolist()}: "
                "give 3 and 4 finite numbers (quaternion w, x, y, z)")
        norm = np.linalg.norm(quaternion)
        if norm < 1e-9:
            raise IcarusUserError("render: quaternion (0, 0, 0, 0): give a unit (w, x, y, z)")
        self.data.cam_xpos[0] = position
        self.data.cam_xmat[0] = camera_axes(quaternion / norm, self.camera).reshape(-1)
        self._context.make_current()
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._mjr)
        return np.flipud(self._pixels).copy()  # OpenGL rows run bottom-up

    def close(self) -> None:
        """Free the OpenGL context (the renderer is unusable after)."""
        if self._context is not None:
            self._mjr.free()
            self._context.free()
            self._context = None


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """JPEG bytes of an (H, W, 3) RGB uint8 frame (what the competition camera sends)."""
    import cv2

    check_image(image)
    if not 1 <= int(quality) <= 100:
        raise IcarusUserError(f"JPEG quality {quality}: use 1-100")
    ok, buffer = cv2.imencode(".jpg", image[..., ::-1],
                              [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise RuntimeError("OpenCV could not encode the frame as JPEG")
    return buffer.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """(H, W, 3) RGB uint8 frame of JPEG bytes; a one-line error if they are not a JPEG."""
    import cv2

    raw = np.frombuffer(bytes(data), dtype=np.uint8)
    image = cv2.imdecode(raw, cv2.IMREAD_COLOR) if raw.size else None
    if image is None:
        raise IcarusUserError(f"decode_jpeg: {raw.size} bytes that are not a JPEG image; "
                              "pass a whole frame (all its chunks)")
    return np.ascontiguousarray(image[..., ::-1])


def check_image(image: np.ndarray, camera: CameraConfig | None = None) -> None:
    """One-line error unless ``image`` is a non-empty (H, W, 3) uint8 RGB frame (of the
    camera's size when ``camera`` is given)."""
    shape = getattr(image, "shape", None)
    dtype = getattr(image, "dtype", None)
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 \
            or image.size == 0:
        raise IcarusUserError(
            f"image of shape {shape}: give an (H, W, 3) RGB frame (decode_jpeg reads a JPEG)")
    if dtype != np.uint8:
        raise IcarusUserError(f"image of dtype {dtype}: give uint8 RGB (0-255)")
    if camera is not None and image.shape[:2] != (camera.height, camera.width):
        raise IcarusUserError(
            f"image of {image.shape[1]}x{image.shape[0]} px, camera {camera.width}x"
            f"{camera.height}: give frames of the camera's size or set [env.camera] width "
            "and height to the frame's")
