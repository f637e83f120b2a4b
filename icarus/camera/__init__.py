"""The camera: its model (``model``: intrinsics, extrinsics, projection and the gate-corner
features of the deployable observation), rendering a course from a pose (``render``,
MuJoCo's offscreen renderer, JPEG), the gate-corner detector on frames (``detector``) and
the loop that turns an env's drones into detected corners frame by frame (``frames``).

Only the model is imported here: rendering and detection load MuJoCo's GL context and
OpenCV when they are first used.
"""

from .model import CameraConfig, body_to_optical, corner_features, project

__all__ = ["CameraConfig", "body_to_optical", "corner_features", "project"]
