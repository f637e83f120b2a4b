"""``icarus probe``: the first seconds on race day settle what second-hand sources disagree on.

On the live simulator, from its IMU alone (round 2 sends no pose), the probe flies:

1. the start: the accelerometer while the drone is held there before GO gives its tilt;
2. a burst: full throttle for 0.16 s, the specific thrust it reads is ``a_max``;
3. a hold: a vertical-velocity loop on the strapdown estimate (gyro-integrated attitude,
   ``R f - g`` integrated) for 1.2 s; each period's throttle and accelerometer fit the power
   throttle curve ``a = a_max * throttle ** k``, whose hover point is the hover throttle;
4. rate steps: +1 then -1 rad/s for 0.2 s each on roll, pitch and yaw in turn (the angle
   comes back), the steady gyro over the command is that axis's signed gain;
5. a slow descent.

Commands leave with every sign +1, no rate scale and a linear throttle, so what it measures
is the simulator's own reading: the backend options it writes (``roll_sign``,
``pitch_sign``, ``yaw_sign``, ``rate_scale``, ``hover_throttle``) make the client's
commands mean what the pilot meant, and the drone file carries the full-throttle thrust
(``thrust_to_weight``). The rate loop's time constant is not fitted (an IMU at 18-63 Hz
does not resolve a 30 ms response).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import IcarusUserError
from ..state import GRAVITY, DroneState, euler_to_quat, quat_to_rotmat
from .client import PeerLink

STEP_RATE = 1.0  # rad/s, the rate steps
STEP_TIME = 0.2  # s per half step


@dataclass
class ProbeResult:
    """What the probe measured (FRD/FLU alike: a sign is the same in both)."""

    signs: tuple[int, int, int]  # roll, pitch, yaw: achieved rate sign per commanded
    rate_gains: tuple[float, float, float]  # |achieved / commanded| in the steady state
    full_throttle_accel: float  # m/s^2, specific thrust at throttle 1
    throttle_exponent: float  # k of a = a_max * throttle ** k (1: linear)
    hover_throttle: float
    samples: int  # IMU samples used

    def backend_options(self) -> dict:
        """The ``mavlink`` options that make commands mean what the pilot meant."""
        out = {"roll_sign": self.signs[0], "pitch_sign": self.signs[1],
               "yaw_sign": self.signs[2],
               "rate_scale": [round(g, 3) for g in self.rate_gains]}
        if abs(self.throttle_exponent - 1.0) > 0.05:
            out["hover_throttle"] = round(self.hover_throttle, 4)
        return out

    def drone(self, base, name: str = "probed"):
        """``base`` (a DroneParams) with the measured full-throttle thrust."""
        return base.model_copy(update={
            "name": name, "thrust_to_weight": round(self.full_throttle_accel / GRAVITY, 3),
            "description": f"{base.name} with the full-throttle thrust `icarus probe` measured "
                           "on the live simulator"})

    def table(self) -> list[tuple[str, str]]:
        axes = ("roll", "pitch", "yaw")
        rows = [(f"{a} sign, gain", f"{s:+d}, {g:.3f}")
                for a, s, g in zip(axes, self.signs, self.rate_gains, strict=True)]
        return [*rows, ("full-throttle thrust", f"{self.full_throttle_accel:.2f} m/s^2"),
                ("throttle curve", "linear" if abs(self.throttle_exponent - 1) <= 0.05 else
                 f"power {self.throttle_exponent:.3f}"),
                ("hover throttle", f"{self.hover_throttle:.4f}"),
                ("IMU samples", str(self.samples))]


class _Strapdown:
    """Attitude from the gyro, velocity from the accelerometer (world z up, FLU body)."""

    def __init__(self, accel_at_rest: np.ndarray):
        f = accel_at_rest / np.linalg.norm(accel_at_rest)
        roll, pitch = math.atan2(f[1], f[2]), math.atan2(-f[0], math.hypot(f[1], f[2]))
        self.R = quat_to_rotmat(euler_to_quat(np.array([[roll, pitch, 0.0]])))[0]
        self.velocity = np.zeros(3)
        self.height = 0.0
        self.last_usec: int | None = None

    def update(self, usec: int, accel: np.ndarray, gyro: np.ndarray) -> None:
        if self.last_usec is not None and usec > self.last_usec:
            dt = (usec - self.last_usec) / 1e6
            w = gyro * dt
            angle = float(np.linalg.norm(w))
            if angle > 0:
                k = w / angle
                kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                self.R = self.R @ (np.eye(3) + math.sin(angle) * kx
                                   + (1 - math.cos(angle)) * kx @ kx)
            accel_world = self.R @ accel - np.array([0.0, 0.0, GRAVITY])
            if self.height <= 0.0 and accel_world[2] < 0:  # on the ground: held up
                accel_world[:] = 0.0
                self.velocity[:] = 0.0
            self.velocity += accel_world * dt
            self.height = max(0.0, self.height + self.velocity[2] * dt)
        self.last_usec = usec

    @property
    def tilt_cos(self) -> float:
        return float(max(self.R[2, 2], 0.5))


def probe(link: PeerLink, say: Callable[[str], None] = print) -> ProbeResult:
    """Fly the probe on ``link`` (sim_reset, signs +1, linear throttle); see the module."""
    o = link.options
    if (o.roll_sign, o.pitch_sign, o.yaw_sign) != (1, 1, 1) or tuple(o.rate_scale) != (1, 1, 1) \
            or not link.curve.linear:
        raise IcarusUserError("the probe measures the simulator's own reading: run it with "
                              "the default signs, rate_scale and a linear throttle")
    a_nominal = link.drone.max_collective_accel
    log: list = []
    link.imu_log = log
    link.reset(DroneState.zeros(1), 0)
    periods: list[tuple[float, np.ndarray, int]] = []  # (throttle, FLU rates, IMU samples)

    def fly(throttle: float, rates=(0.0, 0.0, 0.0)) -> None:
        rates = np.asarray(rates, dtype=np.float64)
        before = len(log)
        link.advance(np.array([float(np.clip(throttle, 0, 1)) * a_nominal, *rates]))
        periods.append((float(np.clip(throttle, 0, 1)), rates, before))
        for sample in log[before:]:
            nav.update(*sample)

    n = lambda seconds: max(1, round(seconds * link.control_hz))  # noqa: E731
    held = [s[1] for s in log[-5:] if np.linalg.norm(s[1]) > 0.5 * GRAVITY]
    if not held:  # 1. the start: held before GO (the reset's wait), else sitting on a pad
        raise IcarusUserError(f"the simulator at {link.name} sent no HIGHRES_IMU of a drone at "
                              "rest before the race started; the probe reads the IMU")
    nav = _Strapdown(np.mean(held, axis=0))
    start = len(periods)
    for _ in range(n(0.16)):  # 2. the burst
        fly(1.0)
    burst = [s[1][2] for s in log[periods[start + n(0.16) // 2][2]:]]
    a_max = float(np.median(burst))
    if not a_max > GRAVITY:
        raise IcarusUserError(f"full throttle read {a_max:.2f} m/s^2 on {link.name}, not "
                              "enough to lift off: is the drone armed (backend option arm)?")
    integral = 0.0
    hover_guess = GRAVITY / a_max
    hold_from = len(periods)

    def hold_throttle() -> float:
        nonlocal integral
        vz, h = float(nav.velocity[2]), nav.height
        integral += -vz * link.dt
        target = 0.0 if h > 1.0 else 1.0  # climb back when it sank low
        u = hover_guess + 0.05 * (target - vz) + 0.2 * integral
        return float(np.clip(u / nav.tilt_cos, 0.02, 0.95))

    for _ in range(n(1.2)):  # 3. the hold
        fly(hold_throttle())
    fit_t, fit_a = [], []
    for k in range(hold_from + n(0.3), len(periods)):  # after the burst's climb settles
        throttle, _, first = periods[k]
        last = periods[k + 1][2] if k + 1 < len(periods) else len(log)
        for s in log[first:last]:
            if 0.05 < throttle < 0.95 and s[1][2] > 0.5:
                fit_t.append(math.log(throttle))
                fit_a.append(math.log(s[1][2] / a_max))
    if len(fit_t) < 5:
        raise IcarusUserError(f"the hold on {link.name} gave {len(fit_t)} usable IMU samples; "
                              "the probe needs a steady IMU stream")
    exponent = float(np.dot(fit_t, fit_a) / np.dot(fit_t, fit_t))  # through (1, a_max)
    hover = float((GRAVITY / a_max) ** (1.0 / exponent))
    gains = []
    for axis in range(3):  # 4. rate steps
        ratios = []
        for sign in (1.0, -1.0):
            rates = np.zeros(3)
            rates[axis] = sign * STEP_RATE
            first = None
            for j in range(n(STEP_TIME)):
                fly(hold_throttle(), rates)
                if j == n(STEP_TIME) // 2:
                    first = len(log)
            steady = [s[2][axis] for s in log[first:]]
            if steady:
                ratios.append(float(np.mean(steady)) / (sign * STEP_RATE))
        for _ in range(n(0.2)):
            fly(hold_throttle())
        gains.append(float(np.mean(ratios)) if ratios else math.nan)
    for _ in range(n(0.5)):  # 5. down slowly
        fly(hover * 0.9)
    link.advance(np.zeros(4))
    link.imu_log = None
    if not np.isfinite(gains).all() or min(abs(g) for g in gains) < 0.05:
        raise IcarusUserError(f"the rate steps on {link.name} read gains {gains}: an axis did "
                              "not respond; check the rate flag (backend option rate_flag)")
    result = ProbeResult(tuple(int(np.sign(g)) for g in gains), tuple(abs(g) for g in gains),
                         a_max, exponent, hover, len(log))
    return result


def write_probe(result: ProbeResult, base_drone, out: Path) -> tuple[Path, Path]:
    """``out``.toml ([env] drone and backend_options) and ``out``-drone.toml; their paths."""
    from ..files import write_toml

    out = Path(out)
    drone_path = out.with_name(out.stem + "-drone.toml")
    drone_path.write_text(result.drone(base_drone).to_toml())
    config = {"env": {"drone": str(drone_path.name), "backend": "mavlink",
                      "backend_options": result.backend_options()}}
    out.write_text("# measured by `icarus probe` on the live simulator\n" + write_toml(config))
    return out, drone_path


def run_probe(connect: str, drone: str = "racer", backend_options: dict | None = None,
              out: Path | None = None, control_hz: int = 50,
              say: Callable[[str], None] = print) -> dict:
    """Connect to the simulator at ``connect``, probe it and (``out``) write the options and
    the drone file; returns the report (the measured figures, the options, the files)."""
    from ..drone import resolve_drone
    from .client import MavlinkOptions

    base = resolve_drone(drone)
    options = {**(backend_options or {}), "address": connect}
    options.setdefault("lockstep", False)
    options["reset"] = "sim_reset"
    for key in ("roll_sign", "pitch_sign", "yaw_sign", "rate_scale", "hover_throttle",
                "throttle_table"):
        if key in options:
            raise IcarusUserError(f"backend option {key}: the probe measures it; leave it out")
    link = PeerLink(MavlinkOptions.model_validate(options), base, control_hz)
    try:
        result = probe(link, say)
    finally:
        link.close()
    report = {"signs": list(result.signs), "rate_gains": list(result.rate_gains),
              "full_throttle_accel": result.full_throttle_accel,
              "throttle_exponent": result.throttle_exponent,
              "hover_throttle": result.hover_throttle, "imu_samples": result.samples,
              "backend_options": result.backend_options(), "table": result.table(),
              "config": None, "drone_file": None}
    if out is not None:
        config, drone_file = write_probe(result, base, out)
        report["config"], report["drone_file"] = str(config), str(drone_file)
    return report
