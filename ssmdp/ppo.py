"""SB3 PPO as every stage here uses it: built from :class:`~ssmdp.config.PPOSettings`, trained with
periodic selection on held-out episodes, keeping the best checkpoint.

PPO on MuJoCo is unstable between checkpoints, so the artefact is the best one seen on the
selection episodes, never simply the last.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv

from ssmdp.artefacts import ACTIVATIONS
from ssmdp.config import PPOSettings
from ssmdp.io import atomic_save
from ssmdp.layout import CURVE_FILE, MANIFEST_FILE, MODEL_FILE


def with_overrides(base: PPOSettings, override: dict) -> PPOSettings:
    """``base`` with the keys of ``override`` (``victim.overrides.<task>``, an ``adversary.scan`` entry)
    replaced."""
    return PPOSettings.model_validate({**base.model_dump(), **override}) if override else base


def build_ppo(settings: PPOSettings, env: VecEnv, seed: int, verbose: int = 0) -> PPO:
    """An SB3 PPO with the given hyperparameters; the learning rate decays linearly to 0 if asked.

    The env is wrapped in SB3's ``VecCheckNan``, so a NaN or inf in an observation, a reward or the
    policy's action stops training at once (see :func:`learn`); SB3's own logger, which would make
    an empty ``/tmp/SB3-<time>`` folder per run, is replaced by one that writes nothing (progress is
    printed by :class:`SelectBest`).
    """
    lr = settings.learning_rate
    schedule = (lambda progress: progress * lr) if settings.anneal_lr else lr
    model = PPO(
        "MlpPolicy",
        VecCheckNan(env, raise_exception=True),
        learning_rate=schedule,
        n_steps=settings.n_steps,
        batch_size=settings.batch_size,
        n_epochs=settings.n_epochs,
        gamma=settings.gamma,
        gae_lambda=settings.gae_lambda,
        clip_range=settings.clip_range,
        ent_coef=settings.ent_coef,
        vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm,
        policy_kwargs=dict(
            net_arch=dict(pi=list(settings.net_arch), vf=list(settings.net_arch)),
            activation_fn=ACTIVATIONS[settings.activation],
            log_std_init=settings.log_std_init,
        ),
        seed=seed,
        device="cpu",
        verbose=verbose,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def learn(
    model: PPO,
    timesteps: int,
    selection: SelectBest,
    what: str,
    artefacts: Sequence[str | Path] = (),
    **kwargs,
) -> PPO:
    """``model.learn`` for ``timesteps`` env steps with ``selection`` as callback.

    If checkpoints are on (:mod:`ssmdp.checkpoint`; ``ssmdp.stage`` turns them on), the run named
    ``what`` is checkpointed at every selection interval and, if a checkpoint of this very run
    exists, resumed from it — the best artefact so far (the files in ``artefacts``, which
    ``selection`` writes) included; a run that had finished is not trained again.

    A NaN or inf caught by ``VecCheckNan`` is re-raised naming ``what`` (task and stage) and the
    env step it happened at.
    """
    from ssmdp import checkpoint

    callback: BaseCallback = selection
    path = checkpoint.checkpoint_path(what)
    if path is not None:
        artefacts = [Path(a) for a in artefacts]
        key = checkpoint.fingerprint(model, what, timesteps)
        state = checkpoint.load_checkpoint(path, key)
        if state is not None:
            checkpoint.resume(model, state, selection, artefacts)
            print(f"[checkpoint] {what}: resumed at env step {model.num_timesteps:,}", flush=True)
            if state["finished"]:
                return model
            timesteps -= model.num_timesteps
            kwargs["reset_num_timesteps"] = False
        callback = CallbackList(
            [selection, checkpoint.Checkpointer(path, selection.every, key, selection, artefacts)]
        )
    try:
        return model.learn(total_timesteps=timesteps, callback=callback, **kwargs)
    except ValueError as err:
        if "nan" not in str(err).lower() and "inf" not in str(err).lower():
            raise
        raise FloatingPointError(
            f"{what}: non-finite value at env step {model.num_timesteps:,}: {err}"
        ) from None


@dataclass
class Selection:
    """What :class:`SelectBest` records: one row per evaluation, and the best so far."""

    curve: list[dict] = field(default_factory=list)
    best_score: float = float("inf")
    best_step: int = -1


class SelectBest(BaseCallback):
    """Every ``every`` env steps, score the current model (lower is better) and save it if best.

    Args:
        every: env steps between evaluations (rounded up to whole rollouts).
        evaluate: model → dict with at least ``score`` (lower is better); the whole dict is logged.
        save: called with the model whenever it is the best so far.
        include_start: also score the model before training, so that a start chosen on purpose
            (the gate's "always attack", a distilled adversary) is kept if training never beats it.
    """

    def __init__(
        self,
        every: int,
        evaluate: Callable[[PPO], dict],
        save: Callable[[PPO], None],
        include_start: bool = False,
    ):
        super().__init__()
        self.every = every
        self.evaluate = evaluate
        self.save = save
        self.include_start = include_start
        self.selection = Selection()
        self._next = every
        self._t0 = time.perf_counter()
        self._resumed = False

    def state(self) -> dict:
        """The record so far, in plain numbers (for :mod:`ssmdp.checkpoint`)."""
        plain = [
            {k: v.item() if hasattr(v, "item") else v for k, v in row.items()} for row in self.selection.curve
        ]
        return {
            "curve": plain,
            "best_score": float(self.selection.best_score),
            "best_step": self.selection.best_step,
            "next": self._next,
        }

    def load_state(self, state: dict) -> None:
        """Continue from :meth:`state`: the start is not scored again."""
        self.selection = Selection(list(state["curve"]), state["best_score"], state["best_step"])
        self._next = state["next"]
        self._resumed = True

    def _on_training_start(self) -> None:
        if self.include_start and not self._resumed:
            self.check()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.check()

    def check(self) -> None:
        row = {"timesteps": int(self.num_timesteps), **self.evaluate(self.model)}
        row["wall_seconds"] = time.perf_counter() - self._t0
        self.selection.curve.append(row)
        if row["score"] < self.selection.best_score:
            self.selection.best_score = row["score"]
            self.selection.best_step = row["timesteps"]
            self.save(self.model)
            # Only a new best is said: every evaluation is in the curve the stage saves and plots.
            print(
                f"[select] new best at {row['timesteps']:>9,} steps: return "
                f"{row.get('return_mean', float('nan')):9.1f}, score {row['score']:10.1f} (lower is better)",
                flush=True,
            )

    def _on_training_end(self) -> None:
        if not self.selection.curve or self.selection.curve[-1]["timesteps"] != self.num_timesteps:
            self.check()


@dataclass(frozen=True)
class Trained:
    """What :func:`learn_and_record` leaves besides the artefact: the selection curve, the kept
    checkpoint's row of it, and the training's wall time."""

    curve: pd.DataFrame
    kept: pd.Series
    wall_seconds: float


def learn_and_record(
    model: PPO, timesteps: int, selection: SelectBest, what: str, out_dir: Path, curve_file: str = CURVE_FILE
) -> Trained:
    """:func:`learn` a gate whose ``selection`` saves ``model.zip`` and ``manifest.json`` to
    ``out_dir``, then close its env and write the selection curve to ``out_dir / curve_file``."""
    t0 = time.perf_counter()
    learn(model, timesteps, selection, what, artefacts=[out_dir / MODEL_FILE, out_dir / MANIFEST_FILE])
    wall = time.perf_counter() - t0
    model.get_env().close()
    curve = pd.DataFrame(selection.selection.curve)
    atomic_save(out_dir / curve_file, lambda p: curve.to_csv(p, index=False))
    kept = curve.loc[curve["timesteps"] == selection.selection.best_step].iloc[0]
    return Trained(curve, kept, wall)
