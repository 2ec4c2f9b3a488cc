"""``params.yaml`` → typed, validated settings.

Every stage reads its settings through :func:`load_params`, so a typo, a wrong type or an
out-of-range value fails here — naming the key, the value and what is allowed — before any
training starts. Models forbid unknown keys and coerce nothing (``strict``), so ``"1e6"`` is not a
number of timesteps and ``epsion`` is not ``epsilon``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

#: The MuJoCo tasks this artefact knows, with the attack budget ε of Zhang et al.'s released models.
TASKS: tuple[str, ...] = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5")

#: Episode seeds of one purpose are ``base, base + 1, …``; bases this far apart never overlap.
SEED_SPAN = 100_000

PositiveInt = Annotated[int, Field(gt=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
UnitOpen = Annotated[float, Field(gt=0, lt=1)]


class ConfigError(ValueError):
    """A ``params.yaml`` value is missing, mistyped or out of range."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Seeds(_Strict):
    """Seeds, one per purpose; episode seeds of different purposes never coincide."""

    train: int = Field(0, ge=0, description="torch / PPO / environment seed for training")
    victim_selection: int = Field(1 * SEED_SPAN, ge=0, description="episodes that pick the best victim checkpoint")
    adversary_selection: int = Field(2 * SEED_SPAN, ge=0, description="episodes that pick the adversary run")
    sarsa: int = Field(3 * SEED_SPAN, ge=0, description="episodes Robust Sarsa fits on and is checked on")
    search: int = Field(4 * SEED_SPAN, ge=0, description="episodes of the β search")
    gate_selection: int = Field(5 * SEED_SPAN, ge=0, description="episodes that pick the gate checkpoint")
    evaluation: int = Field(9 * SEED_SPAN, ge=0, description="the 50 evaluation episodes of every method")

    @model_validator(mode="after")
    def _apart(self) -> Seeds:
        bases = {k: v for k, v in self.model_dump().items() if k != "train"}
        ordered = sorted(bases.items(), key=lambda kv: kv[1])
        for (ka, va), (kb, vb) in zip(ordered, ordered[1:]):
            if vb - va < SEED_SPAN:
                raise ValueError(
                    f"seeds.{ka}={va} and seeds.{kb}={vb} are closer than {SEED_SPAN}: "
                    "their episode seeds could overlap"
                )
        return self


class PPOSettings(_Strict):
    """SB3 PPO hyperparameters (the names are SB3's)."""

    n_envs: PositiveInt = 16
    n_steps: PositiveInt = 256
    batch_size: PositiveInt = 512
    n_epochs: PositiveInt = 10
    learning_rate: PositiveFloat = 3e-4
    anneal_lr: bool = True
    gamma: UnitOpen = 0.99
    gae_lambda: Annotated[float, Field(gt=0, le=1)] = 0.95
    clip_range: PositiveFloat = 0.2
    ent_coef: Annotated[float, Field(ge=0)] = 0.0
    vf_coef: PositiveFloat = 0.5
    max_grad_norm: PositiveFloat = 0.5
    log_std_init: float = 0.0
    net_arch: list[PositiveInt] = Field(default_factory=lambda: [64, 64])
    activation: str = Field("tanh", pattern="^(tanh|relu)$")


class VictimSettings(_Strict):
    """Victim training: PPO on the task with VecNormalize, keeping the best checkpoint."""

    ppo: PPOSettings = PPOSettings()
    clip_obs: PositiveFloat = 10.0
    eval_every: PositiveInt = Field(100_000, description="env steps between selection evaluations")
    selection_episodes: PositiveInt = 10
    final_episodes: PositiveInt = 50
    timesteps: dict[str, PositiveInt]


class Params(_Strict):
    """The whole of ``params.yaml``."""

    tasks: list[str] = Field(min_length=1)
    epsilon: dict[str, UnitOpen]
    seeds: Seeds = Seeds()
    rollout_envs: PositiveInt = Field(16, description="parallel episodes in every evaluation rollout")
    victim: VictimSettings

    @model_validator(mode="after")
    def _tasks_known_and_covered(self) -> Params:
        for task in self.tasks:
            if task not in TASKS:
                raise ValueError(f"tasks: unknown task {task!r}; allowed: {', '.join(TASKS)}")
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"tasks: {self.tasks} lists a task twice")
        for section, table in (("epsilon", self.epsilon), ("victim.timesteps", self.victim.timesteps)):
            for task in table:
                if task not in TASKS:
                    raise ValueError(f"{section}: unknown task {task!r}; allowed: {', '.join(TASKS)}")
            missing = [t for t in self.tasks if t not in table]
            if missing:
                raise ValueError(f"{section}: no value for {', '.join(missing)}")
        return self


def _describe(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<top level>"
        value = e.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"  {key}: {e['msg']}{shown}")
    return "invalid params:\n" + "\n".join(lines)


def parse_params(raw: Any) -> Params:
    """Validate an already-loaded mapping; raise :class:`ConfigError` naming each bad key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"params must be a mapping at the top level, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_describe(err)) from None


def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and validate ``params.yaml``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file not found: {path}")
    with path.open() as f:
        try:
            raw = yaml.safe_load(f)
        except yaml.YAMLError as err:
            raise ConfigError(f"{path} is not valid YAML: {err}") from None
    return parse_params(raw)


def episode_seeds(base: int, n: int) -> list[int]:
    """The ``n`` episode seeds of the purpose whose base seed is ``base``."""
    if not 0 < n <= SEED_SPAN:
        raise ConfigError(f"number of episodes must be in 1..{SEED_SPAN}, got {n}")
    return list(range(base, base + n))
