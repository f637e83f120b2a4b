"""The parity table of docs/results.md: MuJoCo against PyBullet with one injected bug each.

    python benchmarks/parity_bugs.py

The injected bugs are the classes of ``tests/test_parity.py`` (the tests assert
that each falls outside the tolerance; this prints by how much). Rows: no bug
and the engine-side bugs on the racer preset, then no bug and the drone-model
bugs with every effect of the drone model on. A second table is the size of an
integrator difference, the basis of the tolerance: MuJoCo on RK4 against
PyBullet's semi-implicit Euler, at three physics rates.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    import test_parity as cases

    from icarus import registry
    from icarus.backends.pybullet import PybulletPhysics
    from icarus.parity import compare_backends

    rows = [("racer", "none", PybulletPhysics, None)]
    rows += [("racer", name, cls, None) for name, cls in cases.INJECTED_BUGS.items()]
    full = cases._full_drone()
    rows.append(("every effect on", "none", PybulletPhysics, full))
    rows += [("every effect on", name, cls, full) for name, cls in
             cases.INJECTED_MODEL_BUGS.items()]
    print("| drone | injected bug | position by 1 s | position by 2 s | attitude by 2 s "
          "| within tolerance |")
    print("| --- | --- | --- | --- | --- | --- |")
    for drone_label, name, cls, drone in rows:
        registry.register_backend("candidate", cls)
        overrides = {} if drone is None else {"drone": drone}
        result = compare_backends("mujoco", "candidate", **overrides)
        ok, _ = result.within()
        one, two = result.at(1.0), result.at(2.0)
        print(f"| {drone_label} | {name} | {100 * one['position_m']:.3g} cm | "
              f"{100 * two['position_m']:.3g} cm | {1000 * two['attitude_rad']:.3g} mrad | "
              f"{'yes' if ok else 'no'} |")

    from icarus.backends.mujoco import MujocoPhysics

    class MujocoRK4(MujocoPhysics):
        integrator = "RK4"

    registry.register_backend("mujoco-rk4", MujocoRK4)
    print()
    print("| MuJoCo RK4 vs PyBullet | position by 1 s | position by 2 s | attitude by 2 s "
          "| within tolerance |")
    print("| --- | --- | --- | --- | --- |")
    for hz in (500, 1000, 2000):
        result = compare_backends("mujoco-rk4", "pybullet", physics_hz=hz)
        ok, _ = result.within()
        one, two = result.at(1.0), result.at(2.0)
        print(f"| {hz} Hz physics | {1000 * one['position_m']:.3g} mm | "
              f"{1000 * two['position_m']:.3g} mm | {1000 * two['attitude_rad']:.3g} mrad | "
              f"{'yes' if ok else 'no'} |")


if __name__ == "__main__":
    main()
