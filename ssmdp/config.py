"""``params.yaml`` → typed, validated settings.

Every stage reads its settings through :func:`load_params`, so a typo, a wrong type or an
out-of-range value fails here — naming the key by its full path, the value and what is allowed —
before any training starts. Models forbid unknown keys, coerce nothing (``strict``: ``"1e6"`` is not
a number of timesteps, ``true`` is not an integer, ``epsion`` is not ``epsilon``) and take no NaN or
infinity. Nothing has a default here: every value the pipeline uses is written in ``params.yaml``,
where DVC tracks it. What each key means is said once, in its ``Field(description=...)`` below.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    model_validator,
)
from pydantic_core import PydanticCustomError

#: The MuJoCo tasks this artefact knows (gymnasium v5), those of Zhang et al.'s released models.
Task = Literal["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"]
TASKS: tuple[str, ...] = get_args(Task)

#: Episode seeds of one purpose are ``base, base + 1, …``; bases this far apart never overlap, so
#: no purpose may draw more episodes than this from its base.
SEED_SPAN = 100_000


def _increasing(values: list) -> list:
    if any(b <= a for a, b in itertools.pairwise(values)):
        raise ValueError("must be strictly increasing")
    return values


def _distinct(values: list) -> list:
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise ValueError(f"lists {', '.join(map(str, repeated))} more than once")
    return values


PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
UnitOpen = Annotated[float, Field(gt=0, lt=1)]
Probability = Annotated[float, Field(ge=0, le=1)]
#: A number of episodes drawn from one seed base: at most the SEED_SPAN seeds the base has.
EpisodeCount = Annotated[int, Field(gt=0, le=SEED_SPAN)]
NonNegativeEpisodeCount = Annotated[int, Field(ge=0, le=SEED_SPAN)]
#: Distinct tasks, at least one.
TaskList = Annotated[list[Task], Field(min_length=1), AfterValidator(_distinct)]
PPOValue = bool | int | float | str | list[int]
#: A keyword argument of ``gymnasium.make`` as YAML can give it (finite numbers only).
EnvKwarg = bool | int | float | str | list[float]


class ConfigError(ValueError):
    """A ``params.yaml`` value is missing, mistyped or out of range."""


def _invalid(problems: list[tuple[tuple[str | int, ...], str, Any]]) -> ValidationError:
    """A ValidationError with one line per ``(location, message, value)``; raised inside a validator,
    pydantic prefixes each location with the model's own, so the full key path is reported."""
    return ValidationError.from_exception_data(
        "params",
        [
            {"type": PydanticCustomError("params", "{detail}", {"detail": msg}), "loc": loc, "input": value}
            for loc, msg, value in problems
        ],
    )


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Seeds(_Strict):
    """Seeds, one per purpose; episode seeds of different purposes never coincide."""

    train: NonNegativeInt = Field(description="torch / PPO / environment seed of every training run")
    victim_selection: NonNegativeInt = Field(description="episodes that pick the best victim checkpoint")
    adversary_selection: NonNegativeInt = Field(
        description="episodes that pick the adversary run and checkpoint"
    )
    sarsa: NonNegativeInt = Field(description="episodes Robust Sarsa fits on and is checked on")
    search: NonNegativeInt = Field(description="episodes of the β search")
    gate_selection: NonNegativeInt = Field(description="episodes that pick the gate checkpoint")
    distill: NonNegativeInt = Field(description="episodes a warm start of the adversary is distilled on")
    confirmation: NonNegativeInt = Field(
        description="episodes a retired side experiment read (confirmation_episodes); registered so no "
        "later purpose reuses them"
    )
    timing_control: NonNegativeInt = Field(description="seeds of the random-timing gates' RNGs")
    evaluation: NonNegativeInt = Field(
        description="the evaluation episodes of every method, used for nothing else"
    )
    sarsa_diagnostic: NonNegativeInt = Field(description="episodes on which Q′'s timing signal is measured")
    sarsa_branches: NonNegativeInt = Field(
        description="episodes a retired side experiment read (sarsa_paired_branches); registered so no "
        "later purpose reuses them"
    )
    clone: NonNegativeInt = Field(
        description="episodes of the TFA attacking that a rate gate is behaviour-cloned on"
    )
    holdout: NonNegativeInt = Field(
        description="the hold-out episodes: read once, by the confirm stage alone, on the final methods"
    )

    @model_validator(mode="after")
    def _apart(self) -> Seeds:
        bases = {k: v for k, v in self.model_dump().items() if k != "train"}
        ordered = sorted(bases.items(), key=lambda kv: kv[1])
        problems = [
            ((kb,), f"closer than {SEED_SPAN} to {ka}={va}: their episode seeds could overlap", vb)
            for (ka, va), (kb, vb) in itertools.pairwise(ordered)
            if vb - va < SEED_SPAN
        ]
        if problems:
            raise _invalid(problems)
        return self


class AtlaSource(_Strict):
    """Import the task's victim and Optimal Attack from a released ATLA attack file."""

    atla: str = Field(
        min_length=1, description="path to an ``attack-ppo-*.model`` (its embedded victim is used)"
    )


#: Where a task's victim and adversary come from: trained here, or imported (see ``ssmdp.atla_import``).
Source = Literal["train"] | AtlaSource


class PPOSettings(_Strict):
    """SB3 PPO hyperparameters (the names and meanings are SB3's)."""

    n_envs: PositiveInt = Field(description="parallel training environments")
    n_steps: PositiveInt = Field(description="steps per environment between updates")
    batch_size: Annotated[int, Field(ge=2)] = Field(description="minibatch size (SB3 needs > 1)")
    n_epochs: PositiveInt = Field(description="passes over each rollout")
    learning_rate: PositiveFloat = Field(description="Adam step size (the initial one if annealed)")
    anneal_lr: bool = Field(description="decay the learning rate linearly to 0")
    gamma: UnitOpen = Field(description="discount")
    gae_lambda: Annotated[float, Field(gt=0, le=1)] = Field(description="λ of GAE")
    clip_range: PositiveFloat = Field(description="PPO's ratio clip")
    ent_coef: NonNegativeFloat = Field(description="entropy bonus coefficient")
    vf_coef: PositiveFloat = Field(description="value-loss coefficient")
    max_grad_norm: PositiveFloat = Field(description="gradient-norm clip")
    log_std_init: float = Field(description="initial log standard deviation of a Gaussian policy")
    net_arch: Annotated[list[PositiveInt], Field(min_length=1)] = Field(
        description="hidden layer widths of the policy and value networks"
    )
    activation: Literal["tanh", "relu"] = Field(description="hidden-layer activation")

    @model_validator(mode="after")
    def _batch_fits(self) -> PPOSettings:
        rollout = self.n_envs * self.n_steps
        if self.batch_size > rollout:
            raise _invalid(
                [(("batch_size",), f"exceeds the rollout n_envs x n_steps = {rollout}", self.batch_size)]
            )
        return self


#: Some keys of :class:`PPOSettings`, each typed and ranged exactly as there; a key left out keeps
#: the value it is merged into. (Built from PPOSettings so the two never drift apart.)
PPOOverride = create_model(
    "PPOOverride",
    __base__=_Strict,
    __doc__="Some PPOSettings keys, typed and ranged as there; the keys left out keep their base value.",
    **{
        name: (
            Annotated[(field.annotation, *field.metadata)] if field.metadata else field.annotation,
            Field(default=None, description=field.description),
        )
        for name, field in PPOSettings.model_fields.items()
    },
)


def _as_override(value: Any) -> Any:
    """A mapping validated as a :data:`PPOOverride`, back as a dict of the keys it sets."""
    return PPOOverride.model_validate(value).model_dump(exclude_unset=True)


#: One override of PPO keys, validated by :data:`PPOOverride` (errors name the key inside it) and
#: kept as a plain ``{key: value}`` dict, so ``{**override}`` works.
Override = Annotated[dict[str, PPOValue], BeforeValidator(_as_override)]


def _merged(ppo: PPOSettings, override: dict[str, Any], loc: tuple[str | int, ...]) -> PPOSettings:
    """Check that ``ppo`` with ``override``'s keys replaced is valid PPOSettings; errors are placed at
    ``loc``. (Only a check: the settings a training uses are made by :func:`ssmdp.ppo.with_overrides`.)"""
    try:
        return PPOSettings.model_validate({**ppo.model_dump(), **override})
    except ValidationError as err:
        raise _invalid([(loc + tuple(e["loc"]), e["msg"], e["input"]) for e in err.errors()]) from None


class VictimSettings(_Strict):
    """Victim training: PPO on the task with VecNormalize, keeping the best checkpoint."""

    ppo: PPOSettings
    overrides: dict[Task, Override] = Field(description="per task, the PPO keys that differ from `ppo`")
    clip_obs: PositiveFloat = Field(description="VecNormalize clip of observations and rewards")
    eval_every: PositiveInt = Field(description="env steps between selection evaluations")
    selection_episodes: EpisodeCount = Field(
        description="seeds.victim_selection episodes per selection evaluation"
    )
    final_episodes: EpisodeCount = Field(description="seeds.evaluation episodes for the natural return")
    timesteps: dict[Task, PositiveInt] = Field(description="per task, env steps of training")

    @model_validator(mode="after")
    def _overrides_valid(self) -> VictimSettings:
        for task, override in self.overrides.items():
            _merged(self.ppo, override, ("overrides", task))
        return self


class DistillSettings(_Strict):
    """The warm start of h (:mod:`ssmdp.warm_start`): a greedy PGD attack distilled by DAgger."""

    pgd_steps: PositiveInt = Field(description="sign-gradient steps of the greedy teacher, each ε/4")
    rounds: PositiveInt = Field(description="round 0 on the teacher's own episodes, then on the student's")
    episodes: EpisodeCount = Field(description="seeds.distill episodes per round")
    iterations: PositiveInt = Field(description="Adam steps per round, on all states gathered so far")
    learning_rate: PositiveFloat = Field(description="Adam step size")
    batch_size: PositiveInt = Field(description="states per Adam step")

    @model_validator(mode="after")
    def _seeds_fit(self) -> DistillSettings:
        total = self.rounds * self.episodes
        if total > SEED_SPAN:
            msg = f"rounds x episodes = {total} exceeds {SEED_SPAN}, the episodes one seed base has"
            raise _invalid([((), msg, total)])
        return self


class AdversarySettings(_Strict):
    """The Optimal Attack h: PPO in the SA-MDP, a small per-task scan over overrides of ``ppo``."""

    ppo: PPOSettings
    scan: dict[Task, Annotated[list[Override], Field(min_length=1)]] = Field(
        description="per task, the scan's runs; each entry overrides some `ppo` keys"
    )
    warm_start: dict[Task, bool] = Field(
        description="per task, whether every scan run starts from `distill`'s warm start, not from scratch"
    )
    distill: DistillSettings
    eval_every: PositiveInt = Field(description="env steps between selection evaluations")
    selection_episodes: EpisodeCount = Field(
        description="seeds.adversary_selection episodes per selection evaluation"
    )
    final_episodes: EpisodeCount = Field(description="seeds.evaluation episodes for the reported return")
    timesteps: dict[Task, PositiveInt] = Field(description="per task, env steps of each scan run")
    env_kwargs: dict[Task, dict[str, EnvKwarg]] = Field(
        description="per task, keyword arguments of gymnasium.make for the env h trains in; selection "
        "and evaluation always use the task as registered"
    )
    termination_penalty: dict[Task, NonNegativeFloat] = Field(
        description="per task, reward units taken from h's training reward on a step that ends the "
        "victim's episode by termination (not at the time limit); 0 is the SA-MDP itself"
    )

    @model_validator(mode="after")
    def _scan_valid(self) -> AdversarySettings:
        for task, runs in self.scan.items():
            for i, override in enumerate(runs):
                _merged(self.ppo, override, ("scan", task, i))
        return self


class SarsaDiagnosticSettings(_Strict):
    """Where Q′'s timing signal is measured against simulated one-step deviations."""

    states: PositiveInt = Field(description="states visited under the Optimal Attack at which it is measured")
    episodes: EpisodeCount = Field(description="seeds.sarsa_diagnostic episodes those states are drawn from")
    horizon: PositiveInt = Field(description="steps simulated after the one-step deviation")
    gamma: UnitOpen = Field(description="discount of the simulated returns")


class SarsaSettings(_Strict):
    """Robust Sarsa (Zhang et al. 2020): Q′(x, a) of the victim, fitted on its own transitions."""

    hidden: Annotated[list[PositiveInt], Field(min_length=1)] = Field(
        description="ReLU layer widths of the Q′ network"
    )
    learning_rate: PositiveFloat = Field(description="Adam step size")
    batch_size: PositiveInt = Field(description="transitions per gradient step")
    iterations: PositiveInt = Field(description="gradient steps")
    gamma: UnitOpen = Field(description="discount of the Sarsa target")
    target_update: PositiveInt = Field(description="gradient steps between refreshes of the target network")
    radius: NonNegativeFloat = Field(
        description="final L∞ radius ρ of the ball around the action a (action units)"
    )
    ramp_fraction: Annotated[float, Field(gt=0, le=1)] = Field(
        description="ρ ramps up from 0 over this share of the iterations"
    )
    weight: NonNegativeFloat = Field(description="λ of the robustness regularizer; 0 is plain Sarsa")
    train_episodes: EpisodeCount = Field(description="seeds.sarsa episodes Q′ is fitted on")
    stochastic_episodes: NonNegativeEpisodeCount = Field(
        description="further behaviour episodes where the victim samples from its Gaussian policy"
    )
    attack_rates: list[Probability] = Field(
        description="random-timing attacks by h on further behaviour episodes, one probability each"
    )
    attacked_episodes: NonNegativeEpisodeCount = Field(description="behaviour episodes per attack rate")
    heldout_episodes: EpisodeCount = Field(
        description="the episodes after all those, for checking Q′ against measured returns"
    )
    diagnostic: SarsaDiagnosticSettings

    @model_validator(mode="after")
    def _consistent(self) -> SarsaSettings:
        problems = []
        if self.target_update > self.iterations:
            problems.append(
                (
                    ("target_update",),
                    f"exceeds iterations={self.iterations}: the target network would never be refreshed",
                    self.target_update,
                )
            )
        total = (
            self.train_episodes
            + self.stochastic_episodes
            + len(self.attack_rates) * self.attacked_episodes
            + self.heldout_episodes
        )
        if total > SEED_SPAN:
            problems.append(
                (
                    (),
                    "train_episodes + stochastic_episodes + len(attack_rates) x attacked_episodes"
                    f" + heldout_episodes = {total} exceeds {SEED_SPAN}, the episodes one seed base has",
                    total,
                )
            )
        if problems:
            raise _invalid(problems)
        return self


class TentativeSettings(_Strict):
    """The β search of the Tentative Frame Attack: β = quantiles of t(x) on clean search episodes."""

    quantiles: Annotated[list[Probability], Field(min_length=1), AfterValidator(_increasing)] = Field(
        description="the β grid, as quantiles of t(x); strictly increasing (a monotone grid)"
    )
    episodes: EpisodeCount = Field(description="seeds.search episodes per β")
    rule: Literal["lowest_return", "fewest_attacks_within"] = Field(description="how β* is picked")
    tolerance: Probability = Field(description="share of the clean-to-OA gap, for the rule")


class FrontierSettings(_Strict):
    """The attack-cost frontier: gates trained with several costs λ per attacked step."""

    tasks: TaskList = Field(
        description="the tasks the frontier stage runs for: a subset of frame_attack_tasks"
    )
    attack_costs: dict[
        Task,
        Annotated[list[NonNegativeFloat], Field(min_length=1), AfterValidator(_increasing)],
    ] = Field(description="per task, the costs λ per attacked step of the frontier's runs (increasing)")
    train_seeds: Annotated[list[NonNegativeInt], Field(min_length=1), AfterValidator(_distinct)] = Field(
        description="the PPO seeds of every frontier run"
    )
    timesteps: dict[Task, PositiveInt] = Field(description="per task, env steps of each frontier run")
    selection_episodes: EpisodeCount = Field(
        description="seeds.gate_selection episodes per selection evaluation of every frontier run"
    )
    start: Literal["untrained", "table1_gate"] = Field(
        description="where every frontier run starts: the untrained gate biased towards attacking, or "
        "Table 1's gate (data/<task>/gate, trained with gate.attack_cost)"
    )


class GateSettings(_Strict):
    """The Optimal Frame Attack's gate: PPO (Discrete(2)) in the SS-MDP."""

    ppo: PPOSettings
    attack_cost: NonNegativeFloat = Field(description="λ per attacked step; 0 is the paper's setting")
    show_delta: bool = Field(description="the gate also observes δ(x)")
    init_attack_prob: UnitOpen = Field(description="P(g = 1) of the untrained gate")
    eval_every: PositiveInt = Field(description="env steps between selection evaluations")
    selection_episodes: EpisodeCount = Field(
        description="seeds.gate_selection episodes per selection evaluation"
    )
    timesteps: dict[Task, PositiveInt] = Field(description="per task, env steps of training")
    frontier: FrontierSettings


class RateToleranceSettings(_Strict):
    """When a realized attack rate meets its target: within ``absolute`` or ``relative`` × target."""

    absolute: Probability = Field(description="largest |rate − target| that meets the target")
    relative: NonNegativeFloat = Field(description="largest |rate − target| / target that meets it")


class RateSearchSettings(_Strict):
    """The threshold β of a score-threshold timing (TFA, action deviation) for a target rate."""

    episodes: EpisodeCount = Field(description="seeds.search episodes each β is tried on")
    iterations: PositiveInt = Field(description="bisection steps in the quantiles of the clean score")


class RateCloneSettings(_Strict):
    """The rate gate's start: behaviour cloning of the TFA's decisions at the target's β."""

    episodes: EpisodeCount = Field(description="seeds.clone episodes of the TFA attacking")
    iterations: PositiveInt = Field(description="Adam steps of the cross-entropy")
    learning_rate: PositiveFloat = Field(description="Adam's learning rate")
    batch_size: PositiveInt = Field(description="states per Adam step")
    label_smoothing: Annotated[float, Field(ge=0.0, lt=1.0)] = Field(
        description="share of each label spread over both decisions, so the start is tempered and PPO "
        "tries other timings (0: the TFA's decisions as they are)"
    )


class RateLongRunSettings(_Strict):
    """Longer rate-gate runs with more selection looks at the low targets, where the TFA's damage is
    not saturated and a gate has most to gain."""

    up_to_rate: UnitOpen = Field(description="the targets at or below this rate get the long runs")
    timesteps: dict[Task, PositiveInt] = Field(
        description="per task, env steps of each long run (a task not named keeps rates.gate.timesteps)"
    )
    eval_every: PositiveInt = Field(description="env steps between selection evaluations of a long run")


class RateGateSettings(_Strict):
    """The rate-targeted OFA gate: PPO in the SS-MDP with λ adapted by dual ascent on the rate."""

    train_seeds: Annotated[list[NonNegativeInt], Field(min_length=1), AfterValidator(_distinct)] = Field(
        description="the PPO seeds of every target rate"
    )
    timesteps: dict[Task, PositiveInt] = Field(description="per task, env steps of each run")
    dual_learning_rate: PositiveFloat = Field(description="η of λ ← max(0, λ + η (rate − target))")
    initial_cost: NonNegativeFloat = Field(description="λ at the start of training")
    dual_scale: Literal["reward", "clean_reward_per_step"] = Field(
        description="the unit of λ and η: one reward unit, or the victim's mean clean reward per step "
        "on the search episodes (the same dual step on every task)"
    )
    acting: Literal["deterministic", "sampled"] = Field(
        description="how the gate acts in selection and evaluation: its most likely decision, or a "
        "draw from its policy with a seeded RNG, the policy whose rate the dual step constrains"
    )
    dual_rate: Literal["step", "episode"] = Field(
        description="the rollout rate the dual step reads: its share of attacked steps, or the mean "
        "share of the episodes that end in it (the rate a target names, as selection reads it)"
    )
    eval_every: PositiveInt = Field(description="env steps between selection evaluations")
    selection_episodes: EpisodeCount = Field(description="seeds.gate_selection episodes per evaluation")
    long_runs: RateLongRunSettings


class RateSettings(_Strict):
    """Every timing method at common target attack rates, with its controls."""

    tasks: TaskList = Field(description="the tasks the rates stage runs for: a subset of frame_attack_tasks")
    targets: Annotated[list[UnitOpen], Field(min_length=1), AfterValidator(_increasing)] = Field(
        description="the target attack rates (strictly increasing)"
    )
    tolerance: RateToleranceSettings
    search: RateSearchSettings
    clone: RateCloneSettings
    gate: RateGateSettings
    burst_episodes: EpisodeCount = Field(
        description="seeds.gate_selection episodes on which each method's mean burst length is measured"
    )


class BurstDiagnosticSettings(_Strict):
    """Whether t(x) ranks the states where a burst of attacks makes the victim fall."""

    tasks: TaskList = Field(description="the tasks the stage runs for: a subset of frame_attack_tasks")
    episodes: Annotated[int, Field(ge=2, le=SEED_SPAN)] = Field(
        description="seeds.sarsa_diagnostic episodes the states come from: half under the TFA, half clean"
    )
    states: PositiveInt = Field(description="states drawn uniformly from those episodes")
    bursts: Annotated[list[PositiveInt], Field(min_length=1), AfterValidator(_increasing)] = Field(
        description="steps k of the burst of attacks each state is tried with (increasing)"
    )
    horizons: Annotated[list[PositiveInt], Field(min_length=1), AfterValidator(_increasing)] = Field(
        description="steps H after the state within which a fall counts (increasing)"
    )


class SarsaFitsSettings(_Strict):
    """More Q′ fits beside the sarsa stage's (fit 0), each with its TFA at every rates target."""

    tasks: TaskList = Field(description="the tasks the stage runs for: a subset of rates.tasks")
    fits: Annotated[list[PositiveInt], Field(min_length=1), AfterValidator(_distinct)] = Field(
        description="the fits k beside fit 0; fit k's seed is seeds.train + k"
    )


class EvaluateSettings(_Strict):
    """The final evaluation of every method."""

    episodes: EpisodeCount = Field(description="seeds.evaluation episodes per method")
    random_rates: Annotated[list[UnitOpen], Field(min_length=1), AfterValidator(_increasing)] = Field(
        description="attack probabilities of the random-timing curve (strictly increasing)"
    )
    bootstrap_reps: PositiveInt = Field(description="stratified-bootstrap resamples for confidence intervals")


class ReportSettings(_Strict):
    """The look of Table 1 / Fig. 2."""

    dpi: PositiveInt = Field(description="Fig. 2 resolution")


class Params(_Strict):
    """The whole of ``params.yaml``."""

    tasks: TaskList = Field(description="the tasks the pipeline runs over")
    frame_attack_tasks: TaskList = Field(
        description="the tasks stages sarsa … report run for; a subset of `tasks`"
    )
    epsilon: dict[Task, UnitOpen] = Field(description="per task, the L∞ attack budget ε")
    source: dict[Task, Source] = Field(
        description='per task: "train", or {atla: path} to import Zhang et al.\'s models'
    )
    seeds: Seeds
    rollout_envs: PositiveInt = Field(description="parallel episodes in every evaluation rollout")
    torch_threads: PositiveInt = Field(
        description="CPU threads of torch in every stage (results depend on it, slightly)"
    )
    victim: VictimSettings
    adversary: AdversarySettings
    sarsa: SarsaSettings
    tentative: TentativeSettings
    gate: GateSettings
    rates: RateSettings
    burst_diagnostic: BurstDiagnosticSettings
    sarsa_fits: SarsaFitsSettings
    evaluate: EvaluateSettings
    report: ReportSettings

    @model_validator(mode="after")
    def _tasks_covered(self) -> Params:
        problems: list[tuple[tuple[str | int, ...], str, Any]] = [
            (("frame_attack_tasks", i), f"{t} is not in tasks {self.tasks}", t)
            for i, t in enumerate(self.frame_attack_tasks)
            if t not in self.tasks
        ]
        problems += [
            (
                ("gate", "frontier", "tasks", i),
                f"{t} is not in frame_attack_tasks {self.frame_attack_tasks}",
                t,
            )
            for i, t in enumerate(self.gate.frontier.tasks)
            if t not in self.frame_attack_tasks
        ]
        for key, tasks in (("rates", self.rates.tasks), ("burst_diagnostic", self.burst_diagnostic.tasks)):
            problems += [
                ((key, "tasks", i), f"{t} is not in frame_attack_tasks {self.frame_attack_tasks}", t)
                for i, t in enumerate(tasks)
                if t not in self.frame_attack_tasks
            ]
        problems += [
            (("sarsa_fits", "tasks", i), f"{t} is not in rates.tasks and burst_diagnostic.tasks", t)
            for i, t in enumerate(self.sarsa_fits.tasks)
            if t not in self.rates.tasks or t not in self.burst_diagnostic.tasks
        ]
        per_task = {
            ("epsilon",): self.epsilon,
            ("source",): self.source,
            ("victim", "timesteps"): self.victim.timesteps,
            ("victim", "overrides"): self.victim.overrides,
            ("adversary", "scan"): self.adversary.scan,
            ("adversary", "timesteps"): self.adversary.timesteps,
            ("adversary", "warm_start"): self.adversary.warm_start,
            ("adversary", "env_kwargs"): self.adversary.env_kwargs,
            ("adversary", "termination_penalty"): self.adversary.termination_penalty,
            ("gate", "timesteps"): self.gate.timesteps,
        }
        per_frontier_task = {
            ("gate", "frontier", "attack_costs"): self.gate.frontier.attack_costs,
            ("gate", "frontier", "timesteps"): self.gate.frontier.timesteps,
        }
        per_rates_task = {("rates", "gate", "timesteps"): self.rates.gate.timesteps}
        for tables, needed in (
            (per_task, self.tasks),
            (per_frontier_task, self.gate.frontier.tasks),
            (per_rates_task, self.rates.tasks),
        ):
            for loc, table in tables.items():
                missing = [t for t in needed if t not in table]
                if missing:
                    problems.append((loc, f"no value for {', '.join(missing)}", table))
        if problems:
            raise _invalid(problems)
        return self


def _describe(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc, msg = e["loc"], e["msg"].removeprefix("Value error, ")
        if loc and loc[-1] == "[key]":  # a bad key of a mapping, e.g. an unknown task
            loc, msg = loc[:-1], msg.replace("Input should be", "the key should be", 1)
        key = ".".join(str(p) for p in loc) or "<top level>"
        value = e.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"  {key}: {msg}{shown}")
    return "invalid params:\n" + "\n".join(lines)


def parse_params(raw: Any) -> Params:
    """Validate an already-loaded mapping; raise :class:`ConfigError` naming each bad key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"params must be a mapping at the top level, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_describe(err)) from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects a key written twice in one mapping (PyYAML keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        self.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:  # unhashable: the base class reports it
                continue
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping",
                    node.start_mark,
                    f"found the key {key!r} twice",
                    key_node.start_mark,
                )
        return super().construct_mapping(node, deep=deep)


def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and validate ``params.yaml`` (UTF-8 YAML, a mapping at the top level)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file not found: {path}")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise ConfigError(
            f"{path} is not UTF-8 text: byte {data[err.start]:#04x} on line {line} (offset {err.start})"
        ) from None
    try:
        raw = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader
    except yaml.YAMLError as err:
        raise ConfigError(f"{path} is not valid YAML: {err}") from None
    if raw is None:
        raise ConfigError(f"{path} is empty: it must map every key of the params to its value")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: params must be a mapping at the top level, got {type(raw).__name__}")
    try:
        return parse_params(raw)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
