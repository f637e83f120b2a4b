"""Export a trained pilot to files that load without running anyone's code.

SB3's ``.zip`` models and ``VecNormalize`` statistics are pickles: loading
one from another team runs whatever it contains. Two safe formats:

- ``weights``: a ``.npz`` of plain arrays (the actor MLP, the observation
  statistics) plus a JSON header, read with ``allow_pickle=False``. It
  records what the pilot expects: the observation layout (name -> slice),
  the action mapping (thrust and body-rate ranges of the drone preset), the
  drone preset and the control rate. `icarus eval --policy FILE.npz` flies it.
- ``onnx``: the same network, observation normalization and action clip
  included, as an ONNX graph (input ``obs`` (N, 39) float32, output
  ``action`` (N, 4)), for flight computers and other runtimes.

Only the exporter itself unpickles (the run you trained yourself).
"""

from __future__ import annotations

import json
import tomllib
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from icarus.drone import DroneParams, resolve_drone
from icarus.errors import IcarusUserError
from icarus.observation import OBS_DIM

from .pilots import FORMAT_VERSION


def interface_meta(drone: str | dict | DroneParams, control_hz: int,
                   observation: str = "race39") -> dict[str, Any]:
    """What a pilot file promises about its inputs and outputs (``drone``: a preset name, a
    drone file, or the drone's fields as a run's config.toml carries them; ``observation``:
    the env's observation layout, ``[env] observation``)."""
    from icarus.observation import layout_of

    params = resolve_drone(drone)
    layout, size = layout_of(observation)
    return {
        "format_version": FORMAT_VERSION,
        "obs_dim": size,
        "action_dim": 4,
        "obs_layout": {name: [s.start, s.stop] for name, s in layout.items()},
        "observation": observation,
        "action_mapping": {
            "thrust": f"(a0 + 1) / 2 * {params.max_collective_accel:.6g} m/s^2 (mass-normalized)",
            "body_rates": f"a[1:] * {list(params.max_body_rate)} rad/s (FLU roll, pitch, yaw)",
        },
        "drone": params.name,
        "drone_params": params.to_dict(),
        "control_hz": control_hz,
    }


def _run_files(run: Path) -> tuple[Path, Path | None, dict[str, Any]]:
    """(model.zip, vecnormalize.pkl or None, training meta) of a run dir or a model file."""
    if run.is_dir():
        candidates = [run / "final" / "model.zip", run / "model.zip"]
        candidates += sorted((run / "checkpoints").glob("step_*/model.zip"), reverse=True)
        model = next((c for c in candidates if c.is_file()), None)
        if model is None:
            raise IcarusUserError(
                f"run directory {run} holds no model (final/model.zip or checkpoints/); "
                "export a directory written by `icarus train --out`"
            )
    elif run.is_file() and run.suffix == ".zip":
        model = run
    else:
        raise IcarusUserError(f"{run}: not a run directory or a PPO .zip model")
    stats = model.parent / "vecnormalize.pkl"
    meta: dict[str, Any] = {}
    run_dir = run if run.is_dir() else model.parent
    from .loader import find_run_config

    config = find_run_config(run_dir)
    if config is not None:
        try:
            data = tomllib.loads(config.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise IcarusUserError(f"{config}: not valid TOML: {exc}") from None
        env, train = data.get("env", {}), data.get("train", {})
        meta = {"drone": env.get("drone", "racer"), "control_hz": env.get("control_hz", 50),
                "observation": env.get("observation", "race39"),
                "backend": train.get("backend"), "track": train.get("track"),
                "seed": train.get("seed"), "env_defaults": eval_defaults(env)}
        from icarus.training.stages import stage_summary

        stages = stage_summary(config.parent)
        if stages:
            meta["stages"] = stages
        if train.get("track") == "generated":  # what eval --tracks must keep clear of
            from icarus.config import TracksConfig

            tracks = TracksConfig.model_validate(data.get("tracks", {}))
            meta.update(track_seeds=list(tracks.seeds),
                        generator=tracks.generator.model_dump())
        if train.get("normalize_obs", True) and not stats.is_file():
            raise IcarusUserError(
                f"{model}: its run ({config}) trained with normalize_obs = true, but "
                f"{stats.name} is missing beside the model; without it the pilot would fly on "
                "unnormalized observations. Export a checkpoint that has it (each "
                "checkpoints/step_N/ does)"
            )
    return model, stats if stats.is_file() else None, meta


def export_weights(run: Path, out: Path, drone: str | dict = "racer",
                   control_hz: int = 50) -> Path:
    """Write the weights-only ``.npz`` pilot of ``run``."""
    model, stats, meta = _run_files(run)
    meta = {**meta, **interface_meta(meta.get("drone", drone), meta.get("control_hz", control_hz),
                                     meta.get("observation", "race39"))}
    return export_pilot(model, stats, out, meta=meta)


def _torch_actor(npz_path: Path):
    """A torch module equal to the NumpyPilot of ``npz_path`` (normalize, MLP, clip)."""
    import torch

    from .pilots import check_format, pilot_output

    with np.load(npz_path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        weights = [data[f"w{i}"] for i in range(meta["layers"])]
        biases = [data[f"b{i}"] for i in range(meta["layers"])]
        size = int(weights[0].shape[1])  # the observation size the network takes
        mean = data["obs_mean"] if "obs_mean" in data else np.zeros(size, np.float32)
        var = data["obs_var"] if "obs_var" in data else None
    check_format(meta, npz_path)
    clip = float(meta.get("clip_obs", 10.0))
    scale = (np.ones(size, np.float32) if var is None
             else 1.0 / np.sqrt(var + meta.get("epsilon", 1e-8))).astype(np.float32)
    activation = torch.nn.Tanh if meta["activation"] == "tanh" else torch.nn.ReLU

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            layers: list[torch.nn.Module] = []
            for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
                linear = torch.nn.Linear(w.shape[1], w.shape[0])
                linear.weight.data = torch.from_numpy(w.copy())
                linear.bias.data = torch.from_numpy(b.copy())
                layers.append(linear)
                if i < len(weights) - 1:
                    layers.append(activation())
            if pilot_output(meta, npz_path) == "tanh":
                layers.append(torch.nn.Tanh())
            self.net = torch.nn.Sequential(*layers)
            self.register_buffer("mean", torch.from_numpy(np.asarray(mean, np.float32)))
            self.register_buffer("scale", torch.from_numpy(scale))
            self.clip_obs = clip if var is not None else float("inf")

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            x = (obs - self.mean) * self.scale
            if var is not None:
                x = torch.clamp(x, -self.clip_obs, self.clip_obs)
            return torch.clamp(self.net(x), -1.0, 1.0)

    return Actor().eval(), meta


def export_onnx(run: Path, out: Path, drone: str | dict = "racer",
                control_hz: int = 50) -> Path:
    """Write the pilot of ``run`` as an ONNX graph (via the weights-only export)."""
    import tempfile

    import torch

    with tempfile.TemporaryDirectory() as tmp:
        npz = export_weights(run, Path(tmp) / "pilot.npz", drone, control_hz)
        actor, meta = _torch_actor(npz)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".tmp")
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated in favour of one that needs onnxscript;
        # for a plain MLP it is exact (tests/test_export.py) and needs nothing more
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            actor, (torch.zeros(1, int(meta.get("obs_dim", OBS_DIM))),), str(partial),
            input_names=["obs"],
            output_names=["action"], dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
            opset_version=17, dynamo=False,
        )
    import onnx

    model = onnx.load(str(partial))
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    onnx.save(model, str(partial))
    partial.replace(out)
    return out


def export_pilot(model_path: Path, vecnormalize_path: Path | None, out: Path,
                 meta: dict[str, Any] | None = None) -> Path:
    """Write the actor of a PPO model (either learner) and its observation statistics as a
    small ``.npz``."""
    from .learners import actor_layers, load_model
    from .pilots import ObsNormalizer

    layers, activation, tanh_mean = actor_layers(load_model(model_path))
    arrays: dict[str, np.ndarray] = {}
    for i, (weight, bias) in enumerate(layers):
        arrays[f"w{i}"], arrays[f"b{i}"] = weight, bias
    norm = ObsNormalizer.from_file(vecnormalize_path)
    info = {"layers": len(layers), "activation": activation, **(meta or {})}
    if tanh_mean:
        info["output"] = "tanh"  # the mean is tanh of the last layer
    info["normalized_obs"] = norm.mean is not None
    if norm.mean is not None:
        # an asymmetric critic's runs normalize the privileged block too: the actor takes
        # only the first inputs
        size = arrays["w0"].shape[1]
        arrays["obs_mean"], arrays["obs_var"] = norm.mean[:size], norm.var[:size]
        info.update(clip_obs=norm.clip, epsilon=norm.epsilon)
    return write_pilot_file(out, info, arrays)


def linear_arrays(linears: list[Any]) -> dict[str, np.ndarray]:
    """``w{i}`` / ``b{i}`` float32 arrays of torch ``Linear`` layers, in order."""
    arrays: dict[str, np.ndarray] = {}
    for i, layer in enumerate(linears):
        arrays[f"w{i}"] = layer.weight.detach().numpy().astype(np.float32)
        arrays[f"b{i}"] = layer.bias.detach().numpy().astype(np.float32)
    return arrays


def write_pilot_file(out: Path, info: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path:
    """The one writer of weights-only pilot files: ``info`` as the ``meta`` JSON and the
    plain ``arrays`` into ``out`` (.npz), atomically (a temporary file renamed)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(tmp, meta=np.array(json.dumps(info)), **arrays)
    tmp.replace(out)
    return out


def eval_defaults(env: dict[str, Any]) -> dict[str, Any]:
    """The env settings a pilot file's own evaluation uses, from its run's ``[env]`` table:
    the training episode time, the camera of a deployable observation and, for a drone
    preset other than the default racer, that drone (a drone file stays with the file's
    ``drone_params``). Episodes start from the track's start pose whatever the training
    did (random start gates train every segment; a lap is timed from the start)."""
    from icarus.drone import PRESETS

    out: dict[str, Any] = {}
    if "episode_time" in env:
        out["episode_time"] = float(env["episode_time"])
    drone = env.get("drone")
    if isinstance(drone, str) and drone in PRESETS and drone != "racer":
        out["drone"] = drone
    if env.get("observation") == "deployable" and env.get("camera"):
        # the camera defines what a deployable pilot sees (its noise and dropouts included)
        out["camera"] = dict(env["camera"])
    return out


def ship_pilot(pilot: Path, out: Path, command: str, **meta: Any) -> Path:
    """Copy the weights-only pilot ``pilot`` to ``out`` (a shipped pilot's file), recording
    the ``command`` that trained it and any further ``meta`` (figures belong in
    docs/results.md, not here). The arrays are copied unchanged."""
    if pilot.suffix != ".npz" or not pilot.is_file():
        raise IcarusUserError(f"{pilot}: not a weights-only pilot (.npz); give a run's "
                              "pilot.npz or the output of `icarus export`")
    with np.load(pilot, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
        info = json.loads(str(data["meta"]))
    info.update(command=command, **meta)
    return write_pilot_file(out, info, arrays)
