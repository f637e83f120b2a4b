"""Training configuration: PPO hyperparameters, the run, the curriculum.

A run is configured by one TOML file with three tables, each validated by
its own closed pydantic model (a misspelled key is an error that names it):

- ``[env]``: ``icarus.env.EnvConfig`` (drone, rates, start randomization,
  ``[env.reward]`` weights and progress mode);
- ``[train]``: ``TrainConfig`` (backend, track, steps, PPO, checkpoints);
- ``[curriculum]``: ``CurriculumConfig`` (3 -> 5 -> 10 gate stages).

Precedence is defaults < file < command-line flags (``load_run_config``).
The resolved ``RunConfig`` is written into every run directory
(``config.toml``), so a run is reproducible from its folder alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .env import EnvConfig
from .errors import IcarusUserError, format_validation_error
from .tracks.generator import GeneratorConfig


class TrainConfig(BaseModel):
    """What to train on, PPO's hyperparameters, and how the run is saved."""

    model_config = ConfigDict(extra="forbid")

    method: Literal["ppo", "dagger"] = Field(
        "ppo", description="'ppo': reinforcement learning (SB3 PPO); 'dagger': distil the "
        "state-based teacher of [distill] into a pilot of this env's observation "
        "(icarus.training.distill).")
    learner: Literal["sbx", "sb3"] = Field(
        "sbx", description="The PPO implementation: 'sbx' (SBX's JAX PPO with a fused "
        "rollout and update, icarus.policies.sbx) or 'sb3' (stable-baselines3's torch PPO, "
        "which trained every shipped pilot). Both read the same recipe; a resumed run "
        "keeps the learner its checkpoint was written by (docs/training.md).")
    backend: str = Field("mujoco", description="Physics backend (see `icarus backends`).")
    track: str = Field(
        "straight-3",
        description="Track name or TOML file; with a curriculum, its family gives the stages; "
        "'generated': a new generated track every episode ([tracks]).",
    )
    steps: int = Field(
        1_000_000, ge=1, le=10_000_000_000, description="Total env steps (all drones) to train."
    )
    seed: int = Field(0, ge=0, description="Seed of the policy init, the env and PPO's sampling.")
    num_envs: int = Field(256, ge=1, le=8192, description="Drones simulated in the one env.")

    # PPO (stable-baselines3 names). Rollout = num_envs * n_steps transitions.
    learning_rate: float = Field(
        3e-4, gt=0, le=1, allow_inf_nan=False, description="Adam step size at the start."
    )
    lr_schedule: Literal["constant", "linear"] = Field(
        "constant", description="'linear' decays the rate to 0 over `steps`."
    )
    n_steps: int = Field(64, ge=1, le=100_000, description="Steps per drone per rollout.")
    batch_size: int = Field(4096, ge=2, description="Minibatch size of the PPO update.")
    n_epochs: int = Field(5, ge=1, le=100, description="Passes over each rollout.")
    gamma: float = Field(0.99, gt=0, le=1, description="Discount factor.")
    gae_lambda: float = Field(0.95, ge=0, le=1, description="GAE lambda.")
    clip_range: float = Field(0.2, gt=0, le=1, description="PPO ratio clip.")
    ent_coef: float = Field(0.0, ge=0, le=1, description="Entropy bonus coefficient.")
    vf_coef: float = Field(0.5, ge=0, le=10, description="Value loss coefficient.")
    max_grad_norm: float = Field(0.5, gt=0, le=100, description="Gradient clip norm.")
    target_kl: float | None = Field(
        None, gt=0, description="Stop an update's epochs early past this KL (None: never)."
    )
    log_std_init: float = Field(
        -0.5, ge=-5, le=2, description="Initial log std of the Gaussian policy."
    )
    action_mean: Literal["linear", "tanh"] = Field(
        "linear",
        description="The Gaussian policy's mean: the action head's output as it is "
        "(linear), or through tanh, so the mean stays inside the action bound [-1, 1] "
        "(samples around it are flown clipped). A linear mean can drift past the bound, "
        "where every sample clips alike and PPO gets no gradient back; a tanh mean cannot, "
        "and unlike action_bound_cost it charges nothing for exploration noise.",
    )
    action_bound_cost: float = Field(
        0.0, ge=0, allow_inf_nan=False,
        description="Reward cost per step of c * sum(max(0, |a| - 1)^2) over the policy's "
        "raw (unclipped) actions; the env flies them clipped to [-1, 1]. A Gaussian mean "
        "past the bound gets no learning signal from clipped samples (all alike), so a "
        "saturated pilot cannot learn to ease off; this cost pulls the mean back (0: off).",
    )
    net_arch: list[int] = Field(
        default_factory=lambda: [256, 256],
        min_length=1, max_length=8, description="Hidden layer sizes of policy and value MLPs "
        "([128, 128] trains about 1.7x faster with the sbx learner but learned circle-8 "
        "worse; docs/results.md, 'A faster learner').",
    )
    activation: Literal["tanh", "relu"] = Field("tanh", description="Hidden activation.")
    normalize_obs: bool = Field(
        True, description="Running observation normalization (VecNormalize), saved with the model."
    )
    normalize_reward: bool = Field(
        False, description="VecNormalize's return scaling (the env's own: [env.reward] normalize)."
    )
    clip_obs: float = Field(10.0, gt=0, le=1000, description="Clip of normalized observations.")
    critic: Literal["same", "privileged"] = Field(
        "same", description="'privileged': asymmetric actor-critic; the critic also sees the "
        "true state (the gate-frame 39-D observation, no sensor noise) and the episode's "
        "randomization draws, the actor only the env's observation (for the deployable "
        "pilot). The exported pilot is the actor alone.")
    torch_threads: int = Field(
        2, ge=0, le=256, description="Torch CPU threads (0: torch's default). Benchmark "
        "configs that must reproduce bit for bit pin 1 (their recorded runs used 1)."
    )
    overlap_update: bool = Field(
        True, description="The sbx learner (sb3 ignores it): run each rollout's update "
        "while the next rollout is collected, acting one update behind (PPO's ratios "
        "use the acting policy's log-probabilities, so the loss stays correct); the "
        "update runs on a second XLA host device with one thread, the env and the acting "
        "network on the other core (icarus.training.threads). Measured in "
        "docs/results.md, 'A faster learner'.")
    jax_threads: int = Field(
        0, ge=0, le=1, description="CPU threads of the sbx learner's XLA programs (0: "
        "XLA's default, every core; 1: one thread, for a training that shares the cores "
        "with another job). Set before JAX starts: the first training of a process decides."
    )
    precision: Literal["auto", "float32", "bfloat16"] = Field(
        "auto", description="Arithmetic of the policy's hidden layers: 'bfloat16' (CPU "
        "autocast; heads, losses and Adam stay float32), 'float32', or 'auto' (bfloat16 "
        "where the CPU has native support, AMX or AVX512-BF16). Reproducible configs pin "
        "'float32'."
    )

    # The run directory.
    checkpoint_every: int = Field(
        250_000, ge=1, description="Write a checkpoint every this many env steps."
    )
    keep_checkpoints: int = Field(3, ge=1, le=1000, description="Checkpoints kept (newest).")
    eval_episodes: int = Field(
        100, ge=0, le=100_000, description="Episodes of the final evaluation report (0: none)."
    )

    @model_validator(mode="after")
    def _batch_fits(self) -> TrainConfig:
        rollout = self.num_envs * self.n_steps
        if self.method == "ppo" and self.batch_size > rollout:
            raise ValueError(
                f"batch_size ({self.batch_size}) exceeds the rollout num_envs x n_steps "
                f"({self.num_envs} x {self.n_steps} = {rollout}); lower it to at most {rollout}"
            )
        return self


class DistillConfig(BaseModel):
    """``[distill]``: teacher-student distillation (DAgger) for ``[train] method = "dagger"``.

    Each iteration flies ``rollout_steps`` control steps in every env with a mixture of
    teacher and student (each env, each step: the teacher with probability ``beta``),
    labels every visited state with the teacher's action, adds the pairs to the dataset
    (the newest ``buffer_size`` kept) and fits the student to the dataset by ``updates``
    Adam steps of mean squared error. ``beta`` starts at ``beta`` and is multiplied by
    ``beta_decay`` after each iteration. The student's network and observation
    normalization follow [train] (``net_arch``, ``activation``, ``clip_obs``).
    """

    model_config = ConfigDict(extra="forbid")

    teacher: str | None = Field(
        None, description="The state-based pilot to distil: a shipped name (`icarus pilots`) "
        "or a pilot file / run directory; it reads its own 39-D observation of the true "
        "state.")
    beta: float = Field(1.0, ge=0, le=1, description="Teacher's share of the first iteration.")
    beta_decay: float = Field(0.5, ge=0, le=1, description="beta's factor per iteration.")
    rollout_steps: int = Field(64, ge=1, le=10_000,
                               description="Control steps per env per iteration.")
    buffer_size: int = Field(2_000_000, ge=1_000, le=50_000_000,
                             description="State-action pairs kept (newest).")
    updates: int = Field(60, ge=1, le=100_000, description="Adam steps per iteration.")
    batch_size: int = Field(2048, ge=16, le=1_000_000, description="Minibatch of an update.")
    learning_rate: float = Field(1e-3, gt=0, le=1, description="Adam's step size.")
    history: int = Field(
        1, ge=1, le=64, description="Observations the student reads: this step's and the "
        "history - 1 before it, newest first (zeros before the episode's start); the pilot "
        "file records it and keeps the stack when flown.")
    recurrent: int = Field(
        0, ge=0, le=4096, description="Hidden units of a GRU student (0: an MLP). Its memory "
        "is its own; it trains through time on the rollout chunks.")
    history_stride: int = Field(
        1, ge=1, le=100, description="Control steps between the stacked observations.")


class CurriculumConfig(BaseModel):
    """Stages of growing gate count on one track family, promoted on success."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(False, description="Train through the stages instead of one track.")
    family: str | None = Field(
        None,
        description="Track family of the stages ('straight', 'circle', 'slalom', ...); "
        "default: the family of [train] track.",
    )
    stages: list[int] = Field(
        default_factory=lambda: [3, 5, 10], min_length=1, max_length=20,
        description="Gate count of each stage, in order.",
    )
    window: int = Field(
        50, ge=1, le=100_000,
        description="Episodes per window; windows do not overlap (each episode counts once).",
    )
    threshold: float = Field(
        0.8, gt=0, le=1, description="Success rate a window must reach to pass."
    )
    confirm: int = Field(
        3, ge=1, le=100,
        description="Passing windows in a row that promote (3: a true success 0.1 under the "
        "threshold is promoted within 2,000 episodes with probability about 2 %).",
    )
    lr_decay: float = Field(
        0.7, gt=0, le=1, description="Learning-rate factor applied at each promotion."
    )

    @model_validator(mode="after")
    def _stages_valid(self) -> CurriculumConfig:
        if any(n < 1 for n in self.stages):
            raise ValueError(f"stages: gate counts must be >= 1, got {self.stages}")
        return self

    def stage_tracks(self, track: str) -> list[str]:
        """Track names of the stages (``family-N``)."""
        family = self.family or _family_of(track)
        return [f"{family}-{n}" for n in self.stages]


def _family_of(track: str) -> str:
    head, sep, tail = str(track).rpartition("-")
    if not sep or not tail.isdigit():
        raise IcarusUserError(
            f"curriculum: cannot tell the track family of {track!r}; set [curriculum] family "
            "(e.g. 'straight' or 'circle') or train on a family track such as straight-3"
        )
    return head


class TracksConfig(BaseModel):
    """Generated tracks for ``[train] track = "generated"``: the generator, the seed range
    training draws from (recorded, so ``icarus eval --tracks generated`` can refuse seeds a
    pilot trained on) and the sampling of difficulty levels."""

    model_config = ConfigDict(extra="forbid")

    seeds: tuple[int, int] = Field(
        (0, 20_000), description="Track seeds training draws from: [low, high)."
    )
    levels: int = Field(
        1, ge=1, le=20,
        description="Difficulty levels (generator.level); the top level is [tracks.generator] "
        "itself. 1: every track at full difficulty.",
    )
    sampling: Literal["uniform", "learning_progress"] = Field(
        "uniform",
        description="How levels are drawn: uniformly, or by learning progress (levels whose "
        "success is changing, see icarus.curriculum.tracks).",
    )
    replay: float = Field(
        0.0, ge=0.0, lt=1.0,
        description="Share of episodes that fly again a track the pilot recently failed "
        "(failed-track replay, icarus.tracks.source.GeneratedTracks); 0: off.",
    )
    replay_size: int = Field(
        1024, ge=1, le=1_000_000,
        description="Failed tracks the replay keeps (the newest; a finished one leaves).",
    )
    generator: GeneratorConfig = Field(default_factory=GeneratorConfig)

    @model_validator(mode="after")
    def _seed_range(self) -> TracksConfig:
        lo, hi = self.seeds
        if not 0 <= lo < hi:
            raise ValueError(f"seeds: a range [low, high) with 0 <= low < high, got [{lo}, {hi}]")
        if self.sampling == "learning_progress" and self.levels < 2:
            raise ValueError("sampling = 'learning_progress' needs levels >= 2 (one level "
                             "leaves nothing to choose); set levels = 5, say")
        return self

    def source(self):
        from .tracks.source import GeneratedTracks

        return GeneratedTracks(self.generator, self.seeds, self.levels, replay=self.replay,
                               replay_size=self.replay_size)


GENERATED = "generated"  # the [train] track name that trains on [tracks]


class RunConfig(BaseModel):
    """The resolved configuration of a training run (written to the run directory)."""

    model_config = ConfigDict(extra="forbid")

    env: EnvConfig = Field(default_factory=EnvConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
    curriculum: CurriculumConfig = Field(default_factory=CurriculumConfig)
    tracks: TracksConfig = Field(default_factory=TracksConfig)
    distill: DistillConfig = Field(default_factory=DistillConfig)

    @model_validator(mode="after")
    def _one_curriculum(self) -> RunConfig:
        if self.env.reward.normalize and self.train.normalize_reward:
            raise ValueError(
                "[env.reward] normalize = true and [train] normalize_reward = true both "
                "scale the reward by a running return std (the env's, then VecNormalize's "
                "of the already scaled reward); keep one: set the other to false")
        if self.train.track == GENERATED and self.curriculum.enabled:
            raise ValueError(
                "[curriculum] (gate-count stages) and track = 'generated' do not combine; "
                "for generated tracks use [tracks] levels and sampling = 'learning_progress'")
        if self.train.method == "dagger":
            if self.distill.teacher is None:
                raise ValueError(
                    "[train] method = 'dagger' needs a teacher: set [distill] teacher to a "
                    "shipped pilot (`icarus pilots`) or a pilot file")
            if self.curriculum.enabled:
                raise ValueError("[train] method = 'dagger' trains on one track or on "
                                 "generated tracks; drop [curriculum] enabled")
            if self.train.critic == "privileged":
                raise ValueError("[train] critic = 'privileged' is PPO's asymmetric "
                                 "actor-critic; DAgger has no critic, drop it")
            if self.train.action_bound_cost > 0:
                raise ValueError(
                    f"[train] action_bound_cost = {self.train.action_bound_cost} is a PPO "
                    "reward cost; DAgger regresses the teacher's actions and has no "
                    "reward, set it to 0 or drop it")
            if self.train.action_mean != "linear":
                raise ValueError(
                    f"[train] action_mean = {self.train.action_mean!r} is PPO's policy head; "
                    "a DAgger student regresses the teacher's clipped actions with a linear "
                    "head, drop it")
        return self

    def track_source(self, track: str | None = None):
        """What ``make_env(track=...)`` gets: the generated-track source or the track name."""
        track = track or self.train.track
        return self.tracks.source() if track == GENERATED else track

    def to_toml(self) -> str:
        """TOML that ``load_run_config`` reads back to the same config."""
        from .files import write_toml

        return write_toml(self.model_dump(mode="json", exclude_none=True))


TABLES = {"env": EnvConfig, "train": TrainConfig, "curriculum": CurriculumConfig,
          "tracks": TracksConfig, "distill": DistillConfig}


def read_config_tables(config_file: Path) -> dict[str, Any]:
    """A config file's tables; an unknown or non-table top-level key is a one-line error."""
    from .files import read_toml

    data = read_toml(Path(config_file), "config")
    unknown = set(data) - set(TABLES)
    if unknown:
        raise IcarusUserError(
            f"{config_file}: unknown table(s) {sorted(unknown)}; valid: {', '.join(TABLES)}"
        )
    for name, table in data.items():
        if not isinstance(table, dict):
            raise IcarusUserError(f"{config_file}: [{name}] must be a table")
    return data


def load_run_config(config_file: Path | None = None, env_flags: dict[str, Any] | None = None,
                    **flags: Any) -> RunConfig:
    """Defaults < ``config_file``'s tables < flags: ``env_flags`` (``[env]`` keys, such as
    ``drone``) and ``flags`` (``[train]`` keys); None means not given."""
    data = read_config_tables(config_file) if config_file is not None else {}
    tables: dict[str, Any] = {}
    for name, model in TABLES.items():
        table = dict(data.get(name, {}))
        source = f"{config_file} [{name}]" if config_file is not None else name
        if name in ("train", "env"):
            given = {k: v for k, v in (flags if name == "train" else env_flags or {}).items()
                     if v is not None}
            table.update(given)
            if given:
                source += " (with command-line options)"
        try:
            tables[name] = model.model_validate(table)
        except ValidationError as exc:
            raise IcarusUserError(format_validation_error(exc, source)) from None
    try:
        return RunConfig(**tables)
    except ValidationError as exc:
        raise IcarusUserError(format_validation_error(exc, str(config_file or "config"))) from None
