"""Robust Sarsa (Zhang et al. 2020): Q′(x, a), an estimate of the victim's own Q-function.

Q′ is an MLP on ``concat(x, a)`` fitted on the victim's unattacked transitions with the Sarsa target
``r + γ·Q′_target(x′, π(x′))·(1 − terminal)``, plus the robustness regularizer of Zhang et al.: the
largest squared change of Q′ when the action moves inside an L∞ ball of radius ρ,

    max over ‖â − a‖∞ ≤ ρ of (Q′(x, a) − Q′(x, â))²,

which is bounded from above by interval bound propagation (IBP) as ``max((Q′ − lb)², (ub − Q′)²)``,
``lb, ub`` being the IBP bounds of Q′ over the ball. ρ ramps linearly from 0 to its final value, as
in their training. The Tentative Frame Attack reads Q′ through :func:`q_values`.

Choices where the paper leaves room:

- Target network: a hard copy of Q′, refreshed every ``target_update`` gradient steps.
- Scale: Q′ is fitted on ``Q / q_scale`` with ``q_scale = mean|r| / (1 − γ)``, so targets are of order
  1 whatever the task's reward scale; the scale is folded into the last layer at the end, so the
  returned network gives Q in the task's own units. The regularizer is computed in the fitting units,
  so its weight λ means the same on every task.
- Time-limit truncation is not termination: the last step of a truncated episode still bootstraps.
- Each transition is paired with its own successor ``(x′, π(x′))`` when collected, not with whatever
  row comes next in a shuffled minibatch (the bug of the public reference code).
"""

from __future__ import annotations

import copy
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ssmdp.config import SarsaSettings
from ssmdp.ibp import interval_bounds
from ssmdp.io import atomic_save
from ssmdp.rollout import Adversary, Gate, Step, rollout
from ssmdp.victim import CheckpointError, Victim

#: Rows of the training history: losses are averaged over windows of ``iterations / HISTORY_ROWS`` steps.
HISTORY_ROWS = 100


class QNetwork(nn.Module):
    """Q′(x, a): ReLU MLP on ``concat(x, a)`` with a scalar output.

    The layers are one flat ``nn.Sequential`` (``self.net``) of Linear and ReLU, which is what
    :func:`ssmdp.ibp.interval_bounds` walks.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.hidden = [int(h) for h in hidden]
        if self.obs_dim <= 0 or self.act_dim <= 0 or any(h <= 0 for h in self.hidden):
            raise ValueError(
                f"QNetwork sizes must be positive, got obs_dim={obs_dim}, act_dim={act_dim}, hidden={hidden}"
            )
        layers: list[nn.Module] = []
        width = self.obs_dim + self.act_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor, a: Tensor) -> Tensor:
        """Batched ``x`` ``(n, obs_dim)`` and ``a`` ``(n, act_dim)`` → Q′ ``(n,)``."""
        return self.net(torch.cat([x, a], dim=-1)).squeeze(-1)

    def action_bounds(self, x: Tensor, a: Tensor, radius: float) -> tuple[Tensor, Tensor]:
        """IBP bounds ``(lb, ub)``, each ``(n,)``, of Q′(x, â) over ‖â − a‖∞ ≤ ``radius``, x fixed."""
        if radius < 0:
            raise ValueError(f"radius must be >= 0, got {radius}")
        lower = torch.cat([x, a - radius], dim=-1)
        upper = torch.cat([x, a + radius], dim=-1)
        lb, ub = interval_bounds(self.net, lower, upper)
        return lb.squeeze(-1), ub.squeeze(-1)


@dataclass(frozen=True)
class Transitions:
    """The victim's own transitions, one row a step, grouped by episode and in time order within it.

    ``x`` is the normalized observation the victim acted on, ``action = π(x)``, ``x_next`` the
    normalized successor observation and ``action_next = π(x_next)``. ``terminal`` is the env's
    ``terminated`` only: a time-limit truncation still bootstraps. An episode that ends on a
    non-terminal row was truncated. ``episode`` is the episode's index into the collection's seeds.
    """

    x: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    x_next: np.ndarray
    action_next: np.ndarray
    terminal: np.ndarray
    episode: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.reward)
        for name in ("x", "action", "x_next", "action_next", "terminal", "episode"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Transitions.{name} has {len(getattr(self, name))} rows, reward has {n}")
        if self.x.shape != self.x_next.shape or self.action.shape != self.action_next.shape:
            raise ValueError("Transitions: x / x_next or action / action_next differ in shape")
        if n and (np.diff(self.episode) < 0).any():
            raise ValueError("Transitions must be grouped by episode, in increasing episode order")

    def __len__(self) -> int:
        return len(self.reward)

    def episode_ends(self) -> np.ndarray:
        """Boolean ``(n,)``: the row is the last step of its episode."""
        ends = np.ones(len(self), dtype=bool)
        ends[:-1] = self.episode[1:] != self.episode[:-1]
        return ends

    def episode_returns(self) -> np.ndarray:
        """Undiscounted return of each episode, in episode order."""
        _, first = np.unique(self.episode, return_index=True)
        return np.add.reduceat(self.reward, first) if len(self) else np.zeros(0)


def collect_transitions(
    victim: Victim,
    task: str,
    seeds: Sequence[int],
    n_envs: int = 16,
    *,
    behaviour: Victim | None = None,
    adversary: Adversary | None = None,
    gate: Gate | None = None,
) -> Transitions:
    """Run one episode per seed and record every transition.

    Args:
        victim: the fixed policy; ``action_next`` is always its clean ``π(x′)``.
        task: gymnasium task id.
        seeds: one reset seed per episode; ``Transitions.episode`` indexes into them.
        n_envs: parallel episodes of the rollout.
        behaviour: what acts (default: the victim itself), e.g. :class:`ssmdp.behaviour.GaussianBehaviour`.
        adversary, gate: h, applied where ``gate`` says; every row's ``action`` is the action taken.
    """
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "x", "action", "reward", "term", "obs")}

    def record(step: Step) -> None:
        for key, value in (
            ("episode", step.episodes),
            ("x", step.x),
            ("action", step.action),
            ("reward", step.reward),
            ("term", step.terminated),
            ("obs", step.next_obs),
        ):
            parts[key].append(np.array(value))

    rollout(behaviour or victim, task, seeds, adversary=adversary, gate=gate, n_envs=n_envs, on_step=record)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    # Rows arrive step by step across episodes; a stable sort groups them by episode and keeps each
    # episode's time order. x′ comes from the same row's next_obs, so no row borrows a neighbour's.
    order = np.argsort(cat["episode"], kind="stable")
    x_next = victim.normalize(cat["obs"][order])
    return Transitions(
        x=cat["x"][order].astype(np.float32),
        action=cat["action"][order].astype(np.float32),
        reward=cat["reward"][order].astype(np.float64),
        x_next=x_next,
        action_next=victim.act(x_next).astype(np.float32),
        terminal=cat["term"][order].astype(bool),
        episode=cat["episode"][order].astype(np.int64),
    )


def fit_robust_sarsa(
    transitions: Transitions, settings: SarsaSettings, seed: int, progress: bool = False
) -> tuple[QNetwork, list[dict]]:
    """Fit Q′ by minibatch Adam on the Sarsa TD loss plus λ × the IBP robustness regularizer.

    Args:
        transitions: the victim's own transitions (:func:`collect_transitions`).
        settings: ``params.sarsa``.
        seed: seeds torch (initial weights) and the minibatch sampler; the same seed gives the same
            weights (for a fixed number of torch threads).
        progress: show a tqdm bar.

    Returns:
        Q′ in the task's reward units, and the history: one row per window of steps with ``step``,
        the window's mean ``td_loss`` and ``robust_loss`` (both in the fitting units, Q / q_scale),
        the ``radius`` ρ at the window's end and ``q_scale``.
    """
    if len(transitions) == 0:
        raise ValueError("fit_robust_sarsa needs at least one transition")
    s = settings
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    obs_dim, act_dim = transitions.x.shape[1], transitions.action.shape[1]

    mean_abs_reward = float(np.abs(transitions.reward).mean())
    q_scale = mean_abs_reward / (1 - s.gamma) if mean_abs_reward > 0 else 1.0

    def tensor(a: np.ndarray) -> Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float32))

    x, a = tensor(transitions.x), tensor(transitions.action)
    x_next, a_next = tensor(transitions.x_next), tensor(transitions.action_next)
    reward = tensor(transitions.reward / q_scale)
    discount = tensor(s.gamma * (1.0 - transitions.terminal))

    q = QNetwork(obs_dim, act_dim, s.hidden)
    target = copy.deepcopy(q).requires_grad_(False)
    optimizer = torch.optim.Adam(q.parameters(), lr=s.learning_rate)
    ramp_steps = max(1, round(s.ramp_fraction * s.iterations))
    window = max(1, s.iterations // HISTORY_ROWS)

    history: list[dict] = []
    td_sum = robust_sum = 0.0
    steps = range(s.iterations)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc="robust sarsa", mininterval=5.0)
    for step in steps:
        if step % s.target_update == 0:
            target.load_state_dict(q.state_dict())
        rho = s.radius * min(1.0, (step + 1) / ramp_steps)
        log_now = (step + 1) % window == 0 or step + 1 == s.iterations
        trained = s.weight > 0 and rho > 0
        idx = torch.as_tensor(rng.integers(0, len(transitions), size=s.batch_size))
        xb, ab = x[idx], a[idx]
        with torch.no_grad():
            y = reward[idx] + discount[idx] * target(x_next[idx], a_next[idx])
        qb = q(xb, ab)
        td = F.mse_loss(qb, y)
        if trained:
            robust = _robust_term(q, xb, ab, qb, rho)
            loss = td + s.weight * robust
        else:
            # Not trained on, but still measured for the history, so runs with and without λ compare.
            with torch.no_grad():
                robust = _robust_term(q, xb, ab, qb, rho) if log_now else torch.zeros(())
            loss = td
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

        td_sum += td.item()
        robust_sum += robust.item()
        if log_now:
            n = (step % window) + 1
            history.append(
                {
                    "step": step + 1,
                    "td_loss": td_sum / n,
                    # Untrained, it was measured on the window's last step only.
                    "robust_loss": robust_sum / n if trained else robust.item(),
                    "radius": rho,
                    "q_scale": q_scale,
                }
            )
            td_sum = robust_sum = 0.0

    # Fold the scale into the last layer: the returned Q′ speaks the task's reward units.
    with torch.no_grad():
        last = q.net[-1]
        last.weight.mul_(q_scale)
        last.bias.mul_(q_scale)
    return q.eval(), history


def _robust_term(q: QNetwork, x: Tensor, a: Tensor, qa: Tensor, radius: float) -> Tensor:
    """IBP upper bound of ``mean over the batch of max over ‖â − a‖∞ ≤ radius of (Q′(x,a) − Q′(x,â))²``."""
    lb, ub = q.action_bounds(x, a, radius)
    return torch.maximum((qa - lb) ** 2, (ub - qa) ** 2).mean()


def q_values(q: QNetwork, x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Batched Q′(x, a): ``x`` ``(n, obs_dim)``, ``a`` ``(n, act_dim)`` → ``(n,)`` float32."""
    x = np.asarray(x, dtype=np.float32)
    a = np.asarray(a, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != q.obs_dim:
        raise ValueError(f"x must have shape (n, {q.obs_dim}), got {x.shape}")
    if a.shape != (len(x), q.act_dim):
        raise ValueError(f"a must have shape ({len(x)}, {q.act_dim}), got {a.shape}")
    with torch.no_grad():
        return q(torch.as_tensor(x), torch.as_tensor(a)).numpy()


def save_q(q: QNetwork, path: str | Path) -> Path:
    """Write Q′ as a plain state dict plus its sizes, atomically (loadable with ``weights_only``)."""
    payload = {
        "state_dict": q.state_dict(),
        "obs_dim": q.obs_dim,
        "act_dim": q.act_dim,
        "hidden": list(q.hidden),
    }
    # Through memory: torch.save names the archive inside the file after the file it writes, so
    # saving straight to atomic_save's random temporary name would make every save's bytes differ.
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_save(path, lambda p: p.write_bytes(buffer.getvalue()))


def load_q(
    path: str | Path, obs_dim: int | None = None, act_dim: int | None = None, *, victim: Victim | None = None
) -> QNetwork:
    """Read a :func:`save_q` file without executing code from it; check its sizes when given.

    With ``victim`` (as :meth:`Victim.load` returns it), ``path`` is the ``q.pt`` of a sarsa
    artefact: its directory's ``manifest.json`` must name the victim's task and fingerprint (Q′
    estimates *that* victim's values) and the file's sha256, and the sizes are the victim's. Without
    it, a manifest beside the file is still checked if there is one. Every failure is a
    :class:`CheckpointError` naming the file.
    """
    from ssmdp.artefacts import expect, read_file, read_manifest, read_verified, victim_identity
    from ssmdp.layout import MANIFEST_FILE

    path = Path(path)
    if victim is not None:
        task, fingerprint = victim_identity(victim, "Q-function")
        manifest = read_manifest(path.parent, "sarsa", task)
        expect(path.parent / MANIFEST_FILE, "victim_sha256", manifest.get("victim_sha256"), fingerprint)
        for name, want in (("obs_dim", obs_dim), ("act_dim", act_dim)):
            if want is not None and want != getattr(victim, name):
                raise ValueError(f"load_q: {name}={want} is not the victim's {getattr(victim, name)}")
        obs_dim, act_dim = victim.obs_dim, victim.act_dim
        data = read_verified(path.parent, manifest, path.name)
    elif (path.parent / MANIFEST_FILE).is_file():
        data = read_verified(path.parent, read_manifest(path.parent, "sarsa"), path.name)
    else:
        data = read_file(path, f"Q-function checkpoint missing: {path}")
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as err:  # UnpicklingError, RuntimeError, EOFError, OSError, BadZipFile, ...
        raise CheckpointError(
            f"{path} is not a readable Q-function checkpoint: {type(err).__name__}: {err}"
        ) from None
    keys = ("state_dict", "obs_dim", "act_dim", "hidden")
    if not isinstance(payload, dict) or any(k not in payload for k in keys):
        raise CheckpointError(f"{path} is not a Q-function checkpoint: it needs the keys {', '.join(keys)}")
    sizes_ok = (
        all(isinstance(payload[k], int) for k in ("obs_dim", "act_dim"))
        and isinstance(payload["hidden"], list)
        and all(isinstance(h, int) for h in payload["hidden"])
    )
    if not sizes_ok:
        raise CheckpointError(f"{path}: obs_dim, act_dim must be ints and hidden a list of ints")
    try:
        q = QNetwork(payload["obs_dim"], payload["act_dim"], payload["hidden"])
        q.load_state_dict(payload["state_dict"])
    except (RuntimeError, ValueError, TypeError, AttributeError) as err:
        raise CheckpointError(f"{path}: the weights do not fit the sizes stored with them: {err}") from None
    for name, want in (("obs_dim", obs_dim), ("act_dim", act_dim)):
        if want is not None and getattr(q, name) != want:
            raise CheckpointError(f"{path}: Q-function has {name}={getattr(q, name)}, expected {want}")
    return q.eval()
