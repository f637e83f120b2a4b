"""``DroneRacingEnv``: the abstract, batched racing environment.

One instance flies ``num_envs`` independent drones; every array has the env
index first. The env owns the race (track, gates, observation, reward,
termination, resets) by composing the pure functions of ``race``,
``observation``, ``reward`` and the observer of its config
(``icarus.observers``); a physics component owns only the drones' motion
(``icarus.physics``: ``Physics`` built from a ``PhysicsSpec``, with ``reset``,
``step``, ``state`` and ``close``). ``make_env(backend=NAME)`` builds the env
around the physics class registered as NAME.

The older form of a backend, a subclass overriding the four hooks
``physics_init``, ``physics_reset``, ``physics_step`` and ``physics_state``
(optional ``physics_close``), still works; by default those hooks build and
call the component.

Vector semantics: ``autoreset_mode`` is ``SAME_STEP``. When an env
terminates or truncates, ``step`` returns the first observation of its next
episode, the last observation of the finished one in ``info["final_obs"]``
(masked by ``info["_final_obs"]``), and the finished episode's statistics in
the other ``info`` arrays. This matches stable-baselines3's ``VecEnv``
contract, which the adapter in ``icarus.policies.sb3.vecenv`` relies on.

Why this module is long: it is the race core, and its parts are in one file so the
order of a step reads top to bottom: ``step`` in named stages (``_advance_physics``,
``_race_events``, ``_reward``, ``_step_info``, ``_end_episodes``), resets, track
assignment per env, randomization draws and the privileged views. The race state is one
dataclass (``race_state.RaceState``); observers, start states, sensors, the physics
component and the config live in their own modules.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pydantic import BaseModel, ValidationError

from .control import action_to_command, check_actions_finite
from .drone import DroneParams, resolve_drone
from .dynamics import DroneBatch, DroneDynamics
from .dynamics.randomize import draw
from .env_config import EnvConfig
from .errors import IcarusUserError, format_validation_error
from .observation import (
    STATE_OBSERVATIONS,
    layout_of,
)
from .observers import Readings, StateObserver, make_observer
from .physics import PhysicsSpec, native_step_count
from .race import CRASH_CAUSES, CRASH_NONE, crash_cause, gate_events
from .race_state import RaceState, StepEvents
from .reward import RewardShaper, progress_potential
from .sensors import imu_readings
from .starts import check_start_clearance, check_start_trajectory, start_states
from .state import GRAVITY, DroneState, quat_to_euler, quat_to_rotmat, world_to_body
from .tracks import Track, TrackBatch
from .tracks.source import FixedTrack, TrackSource, as_track_source

_CRASH_CAUSE_NAMES = np.array(CRASH_CAUSES, dtype=object)


class DroneRacingEnv(VectorEnv):
    """The batched racing env: the race, composed around a physics component
    (``icarus.physics``: ``physics=`` a ``Physics`` class, as ``make_env`` passes the
    registered backend). A subclass that overrides the four ``physics_*`` hooks instead
    is the older form of a backend and still works."""

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": [],
    }
    #: Registry name, set by each backend.
    backend_name: ClassVar[str] = "abstract"
    #: The pydantic model of the backend's ``[env] backend_options`` (None: it takes none).
    options_model: ClassVar[type[BaseModel] | None] = None
    #: For a simulator with an airframe of its own: the drone (preset or file) that describes
    #: it; ``icarus check-backend`` and the contract tests use it when no drone is given.
    default_drone: ClassVar[str | None] = None
    #: Conformance checks the backend is known to fail, with the reason (shown, not hidden).
    known_deviations: ClassVar[dict[str, str]] = {}
    #: A simulator with a fixed step of its own declares its rate here (Hz); the adapter's
    #: ``physics_step`` then advances it ``native_steps()`` steps per control period, which
    #: keeps simulated time on the control clock even when the rate does not divide it.
    native_hz: ClassVar[float | None] = None
    #: The physics component a subclass flies by default (None: given to ``__init__``, or
    #: the subclass overrides the ``physics_*`` hooks itself).
    physics_class: ClassVar[type | None] = None

    def __init__(
        self,
        track: str | Track | list | TrackSource = "straight-3",
        num_envs: int = 1,
        seed: int | None = None,
        config: EnvConfig | dict | None = None,
        physics: type | None = None,
        **overrides: Any,
    ):
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise IcarusUserError(f"num_envs must be a positive integer, got {num_envs!r}")
        self._physics_class = physics or type(self).physics_class
        self.physics = None
        if self._physics_class is not None:  # what the tools read of a backend, from it
            for name in ("backend_name", "options_model", "default_drone", "known_deviations",
                         "native_hz"):
                setattr(self, name, getattr(self._physics_class, name, getattr(self, name)))
        self.config = EnvConfig.build(config, **overrides)
        self.drone: DroneParams = resolve_drone(self.config.drone)
        self.num_envs = int(num_envs)
        self.control_dt = 1.0 / self.config.control_hz
        self.physics_dt = 1.0 / self.config.physics_hz
        self.substeps = self.config.physics_hz // self.config.control_hz
        self.max_steps = int(round(self.config.episode_time * self.config.control_hz))

        self.obs_layout, self.obs_dim = layout_of(self.config.observation)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (self.obs_dim,),
                                                       np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        self.shaper = RewardShaper(self.config.reward, self.num_envs)
        n = self.num_envs
        self.backend_options = self._validate_backend_options()
        self.drone_batch = DroneBatch.from_params(self.drone, self.num_envs)
        self.randomized = bool(self.config.randomize.active)
        if self.randomized:
            self.config.randomize.check_against(self.drone)
        self._draws: dict[str, np.ndarray] = {}
        self._imu_std = np.tile([self.config.imu_accel_noise, self.config.imu_gyro_noise],
                                (self.num_envs, 1))  # (N, 2): accelerometer, gyro
        self._imu_bias = np.zeros((self.num_envs, 6))  # accelerometer xyz, gyro xyz
        self._seed_streams(seed)
        self._obs = np.zeros((n, self.obs_dim), dtype=np.float32)
        self.observer = make_observer(self.config, n, self.max_steps)
        self._state = DroneState.zeros(n)
        self.race = RaceState.zeros(n)  # the race bookkeeping of every env
        self._specific_force = np.zeros((n, 3))  # body frame, the IMU's accelerometer
        self._no_normal = np.zeros((n, 3))
        self._rows = np.arange(n)
        self._native_period = 0  # control periods the simulator's own clock has run
        #: Set by a training adapter whose critic sees the privileged state (asymmetric
        #: actor-critic): ``step`` then also reports ``info["final_privileged"]``.
        self.emit_privileged = False
        self.set_track(track)
        if self.config.observation == "deployable" and self.config.camera.source == "frames":
            from .camera.frames import RenderedCorners  # corners from rendered frames

            first = next((t for t in self.env_tracks if t is not None), None)
            self.observer.frame_source = RenderedCorners(self.config.camera, n,
                                                         first.gates[0] if first else None)
        self.physics_init()

    # --- the physics component (and the hooks of the older subclass form) --------------

    def physics_spec(self) -> PhysicsSpec:
        """What the physics component is built from: nothing else of the env reaches it."""
        max_latency = (self.config.randomize.max_latency(self.drone) if self.randomized
                       else 0.0)
        return PhysicsSpec(
            num_envs=self.num_envs, drone=self.drone, drone_batch=self.drone_batch,
            physics_hz=self.config.physics_hz, control_hz=self.config.control_hz,
            options=self.backend_options, rng=self.backend_rng, seed=self.backend_seed,
            randomized=self.randomized, max_latency=max_latency, config=self.config,
            track=next((t for t in self.env_tracks if t is not None), None),
            max_steps=self.max_steps)

    def physics_init(self) -> None:
        """Build the physics component for ``self.num_envs`` drones of ``self.drone``."""
        if self._physics_class is None:
            raise TypeError(
                f"{type(self).__name__} has no physics: pass physics=<a Physics class> "
                "(icarus.physics), build it with icarus.make_env(backend=NAME), or "
                "override the physics_* hooks")
        self.physics = self._physics_class(self.physics_spec())
        own = self.physics.observer() if hasattr(self.physics, "observer") else None
        if own is not None:  # the simulator's sensors give the observation
            self.observer = own

    def physics_reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        """Set drones ``env_ids`` (int array) to ``state`` (rows in the same order)."""
        self.physics.reset(env_ids, state)

    def physics_step(self, command: np.ndarray) -> None:
        """Advance all drones one control period under the (N, 4) CTBR command."""
        self.physics.step(command)

    def physics_state(self) -> DroneState:
        """The current state of all drones (float64; quaternion scalar-first)."""
        return self.physics.state()

    def physics_close(self) -> None:
        """Release engine resources."""
        if self.physics is not None:
            self.physics.close()

    def native_steps(self) -> int:
        """How many of the simulator's own steps (``native_hz``) this control period takes:
        ``floor((k + 1) r) - floor(k r)`` for period ``k`` and ``r = native_hz /
        control_hz``, so the count alternates (240 Hz under 50 Hz control: 5, 5, 5, 5, 4)
        and after any number of periods the simulator is less than one of its own steps
        from the control clock. Call it once per ``physics_step``."""
        if self.native_hz is None:
            return self.substeps
        k = self._native_period
        self._native_period += 1
        return native_step_count(k, self.native_hz, self.config.control_hz)

    def drone_dynamics(self) -> DroneDynamics:
        """The shared drone model for an engine backend: one instance for every drone,
        reading ``self.drone_batch`` (the per-env figures, randomized per episode) at the
        physics rate. Engine backends of the subclass form call it in ``physics_init``."""
        return self.physics_spec().drone_dynamics()

    # --- gymnasium API ----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs, or those in ``options["reset_mask"]`` (bool (N,))."""
        if seed is not None:
            self._seed_streams(seed)
        mask = None if options is None else options.get("reset_mask")
        if mask is not None and self._needs_reset:
            raise RuntimeError(
                "a masked reset needs every env started first: call reset() without "
                "reset_mask after construction or set_track()"
            )
        ids = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        self._reset_envs(ids, first=self._first_tracks)
        self._needs_reset = self._first_tracks = False
        self._state = self.physics_state()
        self._specific_force_at_rest(ids)
        return self._observe().copy(), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period for every env, in named stages: the physics advances under
        the actions, the race events follow from the two positions, then the reward, the
        info, the observation, and the autoreset of the envs whose episode ended."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, 4):
            raise IcarusUserError(
                f"actions have shape {actions.shape}, expected ({self.num_envs}, 4): one "
                "[thrust, roll rate, pitch rate, yaw rate] row per env"
            )
        check_actions_finite(actions)
        self.race.last_action[:] = actions
        prev = self._state
        state, finite = self._advance_physics(actions, prev)
        events = self._race_events(prev, state, finite)
        reward, components = self._reward(state, events)
        info = self._step_info(state, events, components)
        obs = self._observe(rpy=events.rpy)
        if self.emit_privileged:  # the critic's view of the state each episode ended in
            info["final_privileged"] = self.privileged_observation()
        if events.done.any():
            obs = self._end_episodes(obs, events, info)
        return obs.copy(), reward.astype(np.float32), events.terminated, events.truncated, info

    def _advance_physics(self, actions: np.ndarray, prev: DroneState
                         ) -> tuple[DroneState, np.ndarray]:
        """Stage 1: the physics flies one period; a non-finite state keeps its previous
        values (NaN stays out of observations and rewards) and is reported by ``finite``."""
        self.physics_step(action_to_command(actions, self.drone_batch))
        state = self.physics_state()
        finite = state.is_finite()
        if not finite.all():  # keep NaN out of observations and rewards
            bad = ~finite
            for new, old in zip(
                (state.position, state.quaternion, state.velocity, state.angular_velocity),
                (prev.position, prev.quaternion, prev.velocity, prev.angular_velocity),
                strict=True,
            ):
                new[bad] = old[bad]
        if state.specific_force is not None:
            self._specific_force = state.specific_force
        else:  # estimate: the velocity change over the period, in the body frame at its end
            accel = (state.velocity - prev.velocity) / self.control_dt
            self._specific_force = world_to_body(quat_to_rotmat(state.quaternion),
                                                 accel + np.array([0.0, 0.0, GRAVITY]))
        if not finite.all():
            self._specific_force[~finite] = 0.0
        self._state = state
        self.race.steps += 1
        return state, finite

    def _race_events(self, prev: DroneState, state: DroneState, finite: np.ndarray
                     ) -> StepEvents:
        """Stage 2: gate passages, crashes and episode ends, from the segment prev -> state
        (pure functions of ``icarus.race``); the race state counts the passages."""
        ta, race = self.track_batch, self.race
        target = race.course_index % ta.num_gates
        if ta.hover:
            passed = np.zeros(self.num_envs, dtype=bool)
            frame_hit = passed
        else:
            passed, frame_hit = gate_events(prev.position, state.position, ta, target,
                                            radius=self.drone.collision_radius,
                                            depth=self.config.gate_depth)
        cause = crash_cause(
            state.position, finite, frame_hit, ta, self.drone.collision_radius
        )
        crashed = cause != CRASH_NONE
        passed &= ~crashed
        potential_after = progress_potential(
            state.position, ta.centers[self._rows, target], ta.normals[self._rows, target],
            self.config.reward.progress_mode,
        )
        race.gate_speed_sum[passed] += np.linalg.norm(state.velocity[passed], axis=1)
        race.course_index += passed
        completed = (race.course_index >= ta.course_length) & (not ta.hover)
        truncated = (race.steps >= self.max_steps) & ~crashed & ~completed
        terminated = crashed | completed
        if ta.hover:
            distance = np.linalg.norm(state.position - ta.centers[:, 0], axis=1)
            success = truncated & (distance < self.config.hover_tolerance)
        else:
            success = completed
        return StepEvents(target=target, passed=passed, cause=cause, crashed=crashed,
                          completed=completed, truncated=truncated, terminated=terminated,
                          done=terminated | truncated, success=success,
                          potential_after=potential_after,
                          rpy=quat_to_euler(state.quaternion))

    def _reward(self, state: DroneState, ev: StepEvents) -> tuple[np.ndarray, dict]:
        """Stage 3: the shaped reward and its components; the progress potential moves on
        to the new target gate of the envs that passed one."""
        ta, rows, race = self.track_batch, self._rows, self.race
        reward, components = self.shaper.compute(
            potential_before=race.potential,
            potential_after=ev.potential_after,
            passed=ev.passed,
            crashed=ev.crashed,
            completed=ev.completed,
            velocity=state.velocity,
            # a hover target has no passage direction: no alignment reward there
            gate_normal=self._no_normal if ta.hover else ta.normals[rows, ev.target],
            rpy=ev.rpy,
            angular_velocity=state.angular_velocity,
            dt=self.control_dt,
            done=ev.done,
            view_angle=self._view_angle(state, ta.centers[rows, ev.target])
            if self.config.reward.perception > 0 else None,
        )
        new_target = race.course_index % ta.num_gates
        race.potential = ev.potential_after
        if ev.passed.any():  # re-base the potential on the new target gate
            ids = np.flatnonzero(ev.passed)
            race.potential[ids] = progress_potential(
                state.position[ids], ta.centers[ids, new_target[ids]],
                ta.normals[ids, new_target[ids]],
                self.config.reward.progress_mode,
            )
        return reward, components

    def _step_info(self, state: DroneState, ev: StepEvents, components: dict
                   ) -> dict[str, Any]:
        """Stage 4: what the step reports per env (before any reset of this step)."""
        ta, race = self.track_batch, self.race
        elapsed = race.steps * self.control_dt
        info: dict[str, Any] = {
            "reward_components": components,
            "gates_passed": (race.course_index - race.start_index).copy(),
            "passed_gate": ev.passed,
            "target_gate": race.course_index % ta.num_gates,
            "crash_cause": _CRASH_CAUSE_NAMES[ev.cause],
            "crashed": ev.crashed,
            "success": ev.success,
            # a lap time only for a whole course (from the start pose, not a random gate)
            "lap_time": np.where(ev.completed & (race.start_index == 0), elapsed, np.nan),
            "episode_time": elapsed,
            "start_gate": race.start_index.copy(),
            "speed_at_gates_sum": race.gate_speed_sum.copy(),
            "position": state.position.copy(),  # world, m, before any reset of this step
            "episode_done": ev.done,
        }
        if not self.track_source.fixed:  # which track each env flew this step
            info["track_id"] = race.track_id.copy()
            info["track_level"] = race.track_level.copy()
            info["track_replay"] = race.track_replay.copy()
        if self.randomized:  # the draws of the episode each env flew this step
            info["randomization"] = self.randomization()
        return info

    def _end_episodes(self, obs: np.ndarray, ev: StepEvents, info: dict[str, Any]
                      ) -> np.ndarray:
        """Stage 5: autoreset (SAME_STEP): the finished episodes' last observation goes to
        ``info["final_obs"]`` and those envs start their next episode."""
        info["final_obs"] = obs.copy()
        info["_final_obs"] = ev.done.copy()
        ids = np.flatnonzero(ev.done)
        if not self.track_source.fixed:  # before the new draws: a replay learns from it
            self.track_source.finished(self.race.track_id[ids], self.race.track_level[ids],
                                       ev.success[ids])
        start = self._reset_envs(ids)
        for field in ("position", "quaternion", "velocity", "angular_velocity"):
            getattr(self._state, field)[ids] = getattr(start, field)
        self._specific_force_at_rest(ids)
        return self._observe(ids)  # only the rows of the envs that restarted

    def close(self, **kwargs: Any) -> None:
        if getattr(self, "observer", None) is not None and hasattr(self.observer, "close"):
            self.observer.close()
        self.physics_close()
        super().close(**kwargs)

    def _seed_streams(self, seed: int | None) -> None:
        """One generator per random source, so turning one on leaves the others unchanged:
        start poses (``_rng``, seeded as it always was), sensor noise (``_sensor_rng``), the
        randomization draws (``_drone_rng``), the backend's own (``backend_rng``), the
        tracks of a track source that draws (``_track_rng``) and the camera's pixel noise and
        dropouts (``_camera_rng``)."""
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        sensor, drone, backend, tracks, camera = np.random.SeedSequence(seed).spawn(5)
        self._track_rng = np.random.default_rng(tracks)
        self._camera_rng = np.random.default_rng(camera)
        self._sensor_rng = np.random.default_rng(sensor)
        self._drone_rng = np.random.default_rng(drone)
        #: The backend's own random stream (a simulator with its own noise seeds from it:
        #: ``backend_seed`` is an int drawn from it), re-seeded with every ``reset(seed=)``.
        self.backend_rng = np.random.default_rng(backend)
        self.backend_seed = int(self.backend_rng.integers(2**31 - 1))
        if getattr(self, "physics", None) is not None:  # a component reads spec.rng
            self.physics.spec.rng, self.physics.spec.seed = self.backend_rng, self.backend_seed

    def _validate_backend_options(self) -> BaseModel | None:
        given = self.config.backend_options
        if self.options_model is None:
            if given:
                raise IcarusUserError(
                    f"backend {self.backend_name!r} takes no backend_options, got "
                    f"{sorted(given)}; remove [env] backend_options")
            return None
        try:
            return self.options_model.model_validate(given)
        except ValidationError as exc:
            raise IcarusUserError(format_validation_error(
                exc, f"backend {self.backend_name!r} backend_options")) from None

    def _randomize(self, ids: np.ndarray) -> None:
        """New draws for envs ``ids``: the drone batch rows (the backend's reset then applies
        them to its bodies and drone model) and the IMU's noise and bias."""
        cfg = self.config
        draws = draw(cfg.randomize, self.drone, self._drone_rng, ids.size,
                     {"imu_accel_noise": cfg.imu_accel_noise,
                      "imu_gyro_noise": cfg.imu_gyro_noise})
        sensors = {k: draws.pop(k) for k in list(draws) if k.startswith("imu_")}
        self.drone_batch.apply(ids, draws)
        for column, name in enumerate(("imu_accel_noise", "imu_gyro_noise")):
            if name in sensors:
                self._imu_std[ids, column] = sensors[name][:, 0]
        for part, name in ((slice(0, 3), "imu_accel_bias"), (slice(3, 6), "imu_gyro_bias")):
            if name in sensors:
                self._imu_bias[ids, part] = sensors[name]
        for name, value in {**draws, **sensors}.items():
            self._draws.setdefault(name, np.zeros((self.num_envs, value.shape[1])))[ids] = value

    def randomization(self) -> dict[str, np.ndarray]:
        """The draws of each env's current episode: field -> (N, k) (empty: none)."""
        return {name: value.copy() for name, value in self._draws.items()}

    def _specific_force_at_rest(self, ids: np.ndarray) -> None:
        """A (re)started drone's IMU reads gravity's reaction, as if it had been held still."""
        rotmat = quat_to_rotmat(self._state.quaternion[ids])
        self._specific_force[ids] = world_to_body(
            rotmat, np.tile([0.0, 0.0, GRAVITY], (len(ids), 1)))

    # --- race logic composition --------------------------------------------------------

    def set_track(self, track: str | Track | list | TrackSource) -> None:
        """Fly ``track`` from now on: a name, a file, a ``Track``, a list of them (a track
        per env) or a ``TrackSource``; every env restarts (call ``reset`` after)."""
        source = as_track_source(track)
        fixed = source.track if isinstance(source, FixedTrack) else None
        if isinstance(source, FixedTrack) or hasattr(source, "tracks"):
            for t in [fixed] if fixed is not None else source.tracks:
                self._check_start_clearance(t)
        self._start_lap = self._check_start_trajectory(fixed, source.name)
        self.track_source = source
        self.track_batch = TrackBatch.allocate(self.num_envs, source.max_gates, source.hover)
        if fixed is not None:
            self.track_batch.set_rows(np.arange(self.num_envs), [fixed] * self.num_envs)
        self.env_tracks: list[Track | None] = [fixed] * self.num_envs
        self._needs_reset = True
        self._first_tracks = not source.fixed

    @property
    def track(self) -> Track:
        """The track every env flies (an env with a track per env has none: read
        ``env_tracks[i]``, the track env i flies now)."""
        if isinstance(self.track_source, FixedTrack):
            return self.track_source.track
        raise RuntimeError(
            f"this env flies a track per env ({self.track_source.name}); read env.env_tracks[i]")

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) the drones' world positions now, m (a copy: what an observation without
        position cannot tell an evaluation)."""
        return self._state.position.copy()

    def _assign_tracks(self, ids: np.ndarray, first: bool) -> None:
        """New tracks for envs ``ids`` from the track source (nothing to do when fixed)."""
        source = self.track_source
        if source.fixed or ids.size == 0:
            return
        got = source.first(self.num_envs, self._track_rng) if first else source.draw(
            ids.size, self._track_rng)
        if not hasattr(source, "tracks"):  # drawn anew: check each
            for t in got.tracks:
                self._check_start_clearance(t)
        self.track_batch.set_rows(ids, got.tracks)
        for i, t in zip(ids, got.tracks, strict=True):
            self.env_tracks[i] = t
        self.race.track_id[ids] = got.ids
        self.race.track_level[ids] = got.levels
        self.race.track_replay[ids] = got.replayed

    def _check_start_trajectory(self, track: Track | None, name: str):
        return check_start_trajectory(self.config.start_trajectory, track, name)

    def _check_start_clearance(self, track: Track) -> None:
        check_start_clearance(self.config, track, self.drone.collision_radius)

    def _start_states(self, ids: np.ndarray) -> tuple[DroneState, np.ndarray]:
        """Start states for envs ``ids`` and the course index each starts at."""
        return start_states(self.track_batch, ids, self.config, self._rng, self._start_lap)

    def _reset_envs(self, ids: np.ndarray, first: bool = False) -> DroneState | None:
        """Restart envs ``ids`` (on new tracks, if the source draws); returns their start
        states."""
        if ids.size == 0:
            return None
        self._assign_tracks(ids, first)
        start, course_index = self._start_states(ids)
        if self.randomized:
            self._randomize(ids)
        self.physics_reset(ids, start)
        ta = self.track_batch
        target = course_index % ta.num_gates[ids]
        self.race.steps[ids] = 0
        self.race.course_index[ids] = course_index
        self.race.start_index[ids] = course_index
        self.race.gate_speed_sum[ids] = 0.0
        self.shaper.reset(ids)
        self.race.last_action[ids] = 0.0
        self.observer.reset(ids)
        self.race.potential[ids] = progress_potential(
            start.position, ta.centers[ids, target], ta.normals[ids, target],
            self.config.reward.progress_mode,
        )
        return start

    def _observe(self, ids: np.ndarray | None = None,
                 rpy: np.ndarray | None = None) -> np.ndarray:
        """Fill the observation buffer from the current state (only rows ``ids`` if given)."""
        cfg = self.config
        s = self._state if ids is None else self._state.subset(ids)
        rows = self._rows if ids is None else ids
        rotmat = quat_to_rotmat(s.quaternion)
        specific_force = self._specific_force[rows]
        gyro = s.angular_velocity
        specific_force, gyro = imu_readings(
            specific_force, gyro, self._imu_std[rows], self._imu_bias[rows], cfg, self._draws,
            self._sensor_rng)
        readings = Readings(
            rows=rows, state=s, rotmat=rotmat, rpy=rpy, specific_force=specific_force,
            gyro=gyro, course_index=self.race.course_index[rows], steps=self.race.steps[rows],
            last_action=self.race.last_action[rows], track=self.track_batch,
            env_tracks=self.env_tracks, camera_rng=self._camera_rng)
        out = self._obs if ids is None else np.empty((ids.size, self.obs_dim), dtype=np.float32)
        self.observer.observe(readings, out)
        if ids is not None:
            self._obs[ids] = out
        return self._obs

    def _view_angle(self, state: DroneState, target_centre: np.ndarray) -> np.ndarray:
        """(N,) angle (rad) between the camera's optical axis and the direction to each
        env's target gate centre (the perception reward's)."""
        from .camera import body_to_optical

        axis = body_to_optical(self.config.camera.tilt_deg)[2]  # optical forward, body frame
        rel = world_to_body(quat_to_rotmat(state.quaternion), target_centre - state.position)
        cos = rel @ axis / np.maximum(np.linalg.norm(rel, axis=1), 1e-9)
        return np.arccos(np.clip(cos, -1.0, 1.0))

    def state_observation(self, kind: str = "gate_frame") -> np.ndarray:
        """(N, 39) the ``race39``, ``gate_frame`` or ``gate_pose`` observation of the true
        state (no sensor noise), whatever this env's own observation is: what a privileged
        critic or a state-based teacher (distillation, ``icarus.training.distill``) reads.
        No side effects on the env."""
        if kind not in STATE_OBSERVATIONS:
            raise IcarusUserError(
                f"state observation {kind!r}: use one of {', '.join(STATE_OBSERVATIONS)} (a "
                "39-D observation of the true state)")
        s = self._state
        out = np.empty((self.num_envs, 39), dtype=np.float32)
        return StateObserver(kind, self.max_steps).observe(Readings(
            rows=self._rows, state=s, rotmat=quat_to_rotmat(s.quaternion),
            rpy=quat_to_euler(s.quaternion), specific_force=self._specific_force,
            gyro=s.angular_velocity, course_index=self.race.course_index, steps=self.race.steps,
            last_action=self.race.last_action, track=self.track_batch, env_tracks=self.env_tracks,
            camera_rng=self._camera_rng), out)

    def privileged_observation(self) -> np.ndarray:
        """(N, 39 + D) what a critic may see that a pilot may not: the gate-frame 39-D
        observation of the true state (no sensor noise) and the episode's randomization
        draws (D values, fields in sorted order; none without randomization)."""
        out = self.state_observation("gate_frame")
        draws = [self._draws[k] for k in sorted(self._draws)]
        return np.concatenate([out, *draws], axis=1).astype(np.float32) if draws else out

    @property
    def privileged_dim(self) -> int:
        """Size of ``privileged_observation``'s rows."""
        return 39 + self._draw_width()

    def _draw_width(self) -> int:
        """Values the randomization draws per env (known before the first reset)."""
        if not self.randomized:
            return 0
        probe = draw(self.config.randomize, self.drone, np.random.default_rng(0), 1,
                     {"imu_accel_noise": self.config.imu_accel_noise,
                      "imu_gyro_noise": self.config.imu_gyro_noise})
        return sum(v.shape[1] for v in probe.values())
