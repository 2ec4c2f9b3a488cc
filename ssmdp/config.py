"""``params.yaml`` → typed, validated settings.

Every stage reads its settings through :func:`load_params`, so a typo, a wrong type or an
out-of-range value fails here — naming the key, the value and what is allowed — before any
training starts. Models forbid unknown keys and coerce nothing (``strict``), so ``"1e6"`` is not a
number of timesteps and ``epsion`` is not ``epsilon``. Nothing has a default here: every value the
pipeline uses is written in ``params.yaml``, where DVC tracks it.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

#: The MuJoCo tasks this artefact knows, with the attack budget ε of Zhang et al.'s released models.
TASKS: tuple[str, ...] = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5")

#: Episode seeds of one purpose are ``base, base + 1, …``; bases this far apart never overlap.
SEED_SPAN = 100_000

PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
UnitOpen = Annotated[float, Field(gt=0, lt=1)]
PPOValue = bool | int | float | str | list[int]


class ConfigError(ValueError):
    """A ``params.yaml`` value is missing, mistyped or out of range."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Seeds(_Strict):
    """Seeds, one per purpose; episode seeds of different purposes never coincide."""

    train: NonNegativeInt  # torch / PPO / environment seed of every training run
    victim_selection: NonNegativeInt  # episodes that pick the best victim checkpoint
    adversary_selection: NonNegativeInt  # episodes that pick the adversary run and checkpoint
    sarsa: NonNegativeInt  # episodes Robust Sarsa fits on and is checked on
    search: NonNegativeInt  # episodes of the β search
    gate_selection: NonNegativeInt  # episodes that pick the gate checkpoint
    distill: NonNegativeInt  # episodes a warm start of the adversary is distilled on
    evaluation: NonNegativeInt  # the evaluation episodes of every method, used for nothing else

    @model_validator(mode="after")
    def _apart(self) -> Seeds:
        bases = {k: v for k, v in self.model_dump().items() if k != "train"}
        ordered = sorted(bases.items(), key=lambda kv: kv[1])
        for (ka, va), (kb, vb) in itertools.pairwise(ordered):
            if vb - va < SEED_SPAN:
                raise ValueError(
                    f"seeds.{ka}={va} and seeds.{kb}={vb} are closer than {SEED_SPAN}: "
                    "their episode seeds could overlap"
                )
        return self


class AtlaSource(_Strict):
    """Import the task's victim and Optimal Attack from a released ATLA attack file."""

    atla: str = Field(min_length=1)  # path to an ``attack-ppo-*.model`` (its embedded victim is used)


#: Where a task's victim and adversary come from: trained here, or imported (see ``ssmdp.atla_import``).
Source = Literal["train"] | AtlaSource


class PPOSettings(_Strict):
    """SB3 PPO hyperparameters (the names are SB3's)."""

    n_envs: PositiveInt
    n_steps: PositiveInt
    batch_size: PositiveInt
    n_epochs: PositiveInt
    learning_rate: PositiveFloat
    anneal_lr: bool  # decay the learning rate linearly to 0
    gamma: UnitOpen
    gae_lambda: Annotated[float, Field(gt=0, le=1)]
    clip_range: PositiveFloat
    ent_coef: Annotated[float, Field(ge=0)]
    vf_coef: PositiveFloat
    max_grad_norm: PositiveFloat
    log_std_init: float
    net_arch: list[PositiveInt] = Field(min_length=1)
    activation: Literal["tanh", "relu"]


def _override(ppo: PPOSettings, override: dict[str, Any], where: str) -> PPOSettings:
    """``ppo`` with some keys replaced, validated; unknown keys are an error naming ``where``."""
    unknown = set(override) - set(PPOSettings.model_fields)
    if unknown:
        raise ValueError(f"{where}: unknown PPO keys {sorted(unknown)}")
    return PPOSettings.model_validate({**ppo.model_dump(), **override})


class VictimSettings(_Strict):
    """Victim training: PPO on the task with VecNormalize, keeping the best checkpoint."""

    ppo: PPOSettings
    overrides: dict[str, dict[str, PPOValue]]  # per task, PPO keys that differ from `ppo`
    clip_obs: PositiveFloat  # VecNormalize clip of observations and rewards
    eval_every: PositiveInt  # env steps between selection evaluations
    selection_episodes: PositiveInt
    final_episodes: PositiveInt
    timesteps: dict[str, PositiveInt]

    def ppo_for(self, task: str) -> PPOSettings:
        """``ppo`` with the task's overrides applied."""
        override = self.overrides.get(task, {})
        return _override(self.ppo, override, f"overrides.{task}") if override else self.ppo

    @model_validator(mode="after")
    def _overrides_known(self) -> VictimSettings:
        for task, override in self.overrides.items():
            _override(self.ppo, override, f"overrides.{task}")
        return self


class DistillSettings(_Strict):
    """The warm start of h (:mod:`ssmdp.warm_start`): a greedy PGD attack distilled by DAgger."""

    pgd_steps: PositiveInt  # sign-gradient steps of the greedy teacher, each ε/4
    rounds: PositiveInt  # round 0 on the teacher's own episodes, then on the student's
    episodes: PositiveInt  # seeds.distill episodes per round
    iterations: PositiveInt  # Adam steps per round, on all states gathered so far
    learning_rate: PositiveFloat
    batch_size: PositiveInt

    @model_validator(mode="after")
    def _seeds_fit(self) -> DistillSettings:
        if self.rounds * self.episodes > SEED_SPAN:
            raise ValueError(
                f"rounds x episodes = {self.rounds * self.episodes} exceeds {SEED_SPAN}, "
                "the episodes one seed base has"
            )
        return self


class AdversarySettings(_Strict):
    """The Optimal Attack h: PPO in the SA-MDP, a small per-task scan over overrides of ``ppo``."""

    ppo: PPOSettings
    # per task, the scan's runs; each entry overrides some ppo keys
    scan: dict[str, Annotated[list[dict[str, float]], Field(min_length=1)]]
    # per task, whether every scan run starts from `distill`'s warm start instead of from scratch
    warm_start: dict[str, bool]
    distill: DistillSettings
    eval_every: PositiveInt
    selection_episodes: PositiveInt
    final_episodes: PositiveInt
    timesteps: dict[str, PositiveInt]

    def scan_settings(self, task: str) -> list[PPOSettings]:
        """The PPO settings of each of the task's scan runs."""
        return [
            _override(self.ppo, override, f"scan.{task}[{i}]") for i, override in enumerate(self.scan[task])
        ]

    @model_validator(mode="after")
    def _scan_keys_known(self) -> AdversarySettings:
        for task in self.scan:
            self.scan_settings(task)
        return self


class SarsaSettings(_Strict):
    """Robust Sarsa (Zhang et al. 2020): Q′(x, a) of the victim, fitted on its own transitions."""

    hidden: list[PositiveInt] = Field(min_length=1)  # ReLU layer widths of the Q′ network
    learning_rate: PositiveFloat  # Adam
    batch_size: PositiveInt
    iterations: PositiveInt  # gradient steps
    gamma: UnitOpen
    target_update: PositiveInt  # gradient steps between refreshes of the target network
    radius: NonNegativeFloat  # final L∞ radius ρ of the ball around the action a (action units)
    ramp_fraction: Annotated[float, Field(gt=0, le=1)]  # ρ ramps from 0 over this share of iterations
    weight: NonNegativeFloat  # λ of the robustness regularizer; 0 is plain Sarsa
    train_episodes: PositiveInt  # seeds.sarsa episodes Q′ is fitted on
    heldout_episodes: PositiveInt  # the episodes after those, for checking Q′ against measured returns

    @model_validator(mode="after")
    def _consistent(self) -> SarsaSettings:
        if self.target_update > self.iterations:
            raise ValueError(
                f"target_update={self.target_update} exceeds iterations={self.iterations}: "
                "the target network would never be refreshed"
            )
        total = self.train_episodes + self.heldout_episodes
        if total > SEED_SPAN:
            raise ValueError(
                f"train_episodes + heldout_episodes = {total} exceeds {SEED_SPAN}, "
                "the episodes one seed base has"
            )
        return self


class TentativeSettings(_Strict):
    """The β search of the Tentative Frame Attack: β = quantiles of t(x) on clean search episodes."""

    quantiles: list[Annotated[float, Field(ge=0, le=1)]] = Field(min_length=1)
    episodes: PositiveInt  # seeds.search episodes per β
    rule: Literal["lowest_return", "fewest_attacks_within"]
    tolerance: Annotated[float, Field(ge=0, le=1)]  # share of the clean-to-OA gap, for the rule

    @model_validator(mode="after")
    def _increasing(self) -> TentativeSettings:
        if any(b <= a for a, b in itertools.pairwise(self.quantiles)):
            raise ValueError(
                f"quantiles must be strictly increasing (a monotone β grid), got {self.quantiles}"
            )
        return self


class GateSettings(_Strict):
    """The Optimal Frame Attack's gate: PPO (Discrete(2)) in the SS-MDP."""

    ppo: PPOSettings
    attack_cost: Annotated[float, Field(ge=0)]  # λ per attacked step; 0 is the paper's setting
    show_delta: bool  # the gate also observes δ(x)
    init_attack_prob: Annotated[float, Field(gt=0, lt=1)]  # P(g = 1) of the untrained gate
    eval_every: PositiveInt
    selection_episodes: PositiveInt
    timesteps: dict[str, PositiveInt]


class EvaluateSettings(_Strict):
    episodes: PositiveInt  # seeds.evaluation episodes per method


class ReportSettings(_Strict):
    dpi: PositiveInt  # Fig. 2 resolution


class Params(_Strict):
    """The whole of ``params.yaml``."""

    tasks: list[str] = Field(min_length=1)
    frame_attack_tasks: list[str]  # the tasks stages sarsa … report run for; a subset of `tasks`
    epsilon: dict[str, UnitOpen]
    source: dict[str, Source]  # per task: "train", or {atla: path} to import Zhang et al.'s models
    seeds: Seeds
    rollout_envs: PositiveInt  # parallel episodes in every evaluation rollout
    torch_threads: PositiveInt  # CPU threads of torch in every stage (results depend on it, slightly)
    victim: VictimSettings
    adversary: AdversarySettings
    sarsa: SarsaSettings
    tentative: TentativeSettings
    gate: GateSettings
    evaluate: EvaluateSettings
    report: ReportSettings

    @model_validator(mode="after")
    def _tasks_known_and_covered(self) -> Params:
        for task in self.tasks:
            if task not in TASKS:
                raise ValueError(f"tasks: unknown task {task!r}; allowed: {', '.join(TASKS)}")
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"tasks: {self.tasks} lists a task twice")
        outside = [t for t in self.frame_attack_tasks if t not in self.tasks]
        if outside:
            raise ValueError(f"frame_attack_tasks: {outside} not in tasks {self.tasks}")
        per_task = (
            ("epsilon", self.epsilon),
            ("source", self.source),
            ("victim.timesteps", self.victim.timesteps),
            ("victim.overrides", self.victim.overrides),
            ("adversary.scan", self.adversary.scan),
            ("adversary.timesteps", self.adversary.timesteps),
            ("adversary.warm_start", self.adversary.warm_start),
            ("gate.timesteps", self.gate.timesteps),
        )
        for section, table in per_task:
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
