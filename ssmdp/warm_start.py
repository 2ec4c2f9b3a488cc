"""A warm start for the Optimal Attack h: a greedy gradient attack, distilled into h's policy.

PPO from scratch in the SA-MDP of a high-dimensional task can settle far from the strongest attack:
on Ant-v5 (105-dimensional x), runs of 2.5 M steps left the victim at 369–506, while the greedy
:class:`EffortPGD`, which only drives the victim's actions towards the corners of their box, makes
it jump out of its healthy range within about a hundred steps (a return of about 130). A scan run
may therefore start from a policy that imitates that greedy attack — fitted by DAgger (Ross et al.
2011): the teacher's δ is the label on the states the student itself visits — and PPO then
improves it on the SA-MDP's own reward −r.
The result is still an SB3 PPO over the SA-MDP; only its initial weights differ.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO

from ssmdp.attacks import OptimalAttack, float32_budget
from ssmdp.config import DistillSettings
from ssmdp.rollout import Step, rollout
from ssmdp.seeds import episode_seeds
from ssmdp.victim import SB3Actor, Victim


class EffortPGD:
    """The greedy teacher: per step, the δ in the ε-ball that maximizes the victim's control
    effort Σ clip(π(x + δ))², by projected sign-gradient ascent (PGD, Madry et al. 2018).

    MuJoCo charges a control cost proportional to that sum, and a victim driven to saturated actions
    soon falls. It needs the victim's gradients, so here it only teaches h; it is not one of the
    paper's attacks.

    Args:
        victim: the policy attacked (its actor must be differentiable).
        epsilon: the L∞ budget; ‖δ‖∞ ≤ ε holds exactly in float32.
        steps: ascent steps of size ε/4 from a uniform random start in the ball.
        seed: of the random starts.
    """

    def __init__(self, victim: Victim, epsilon: float, steps: int, seed: int):
        if steps < 1:
            raise ValueError(f"EffortPGD needs at least one step, got {steps}")
        self.victim = victim
        self.epsilon = epsilon
        self._eps32 = float(float32_budget(epsilon))
        self.steps = steps
        self._generator = torch.Generator().manual_seed(seed)
        self._low = torch.as_tensor(victim.action_low)
        self._high = torch.as_tensor(victim.action_high)

    def perturb(self, x: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(x, dtype=np.float32))
        eps = self._eps32
        delta = (torch.rand(x.shape, generator=self._generator) * 2 - 1) * eps
        for _ in range(self.steps):
            delta.requires_grad_(True)
            action = torch.clamp(self.victim.actor(x + delta), self._low, self._high)
            (grad,) = torch.autograd.grad((action**2).sum(), delta)
            delta = torch.clamp(delta.detach() + eps / 4 * grad.sign(), -eps, eps)
        return delta.numpy()


def distill(
    model: PPO,
    victim: Victim,
    task: str,
    teacher: EffortPGD,
    settings: DistillSettings,
    seed_base: int,
    n_envs: int,
) -> list[dict]:
    """Fit the mean of ``model``'s Gaussian policy to the teacher's ``δ / ε``, in place.

    Round 0 collects the states of episodes attacked by the teacher; each later round adds the
    states of episodes attacked by the student so far, labelled by the teacher, and every round
    refits on all states gathered. The loss is the squared error of ``clip(μ_h(x), −1, 1)`` — what
    the attack applies — against the label. Only the actor is fitted; the value head and the
    log-std stay as PPO initialized them. Returns one record per round.
    """
    actor = SB3Actor(model.policy)
    weights = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]
    optimizer = torch.optim.Adam(weights, lr=settings.learning_rate)
    generator = torch.Generator().manual_seed(seed_base)
    states, labels, records = [], [], []
    for round_ in range(settings.rounds):
        by_teacher = round_ == 0

        def label(step: Step, by_teacher: bool = by_teacher) -> None:
            states.append(step.x)
            delta = step.delta if by_teacher else teacher.perturb(step.x)
            labels.append(delta / teacher.epsilon)

        attack = teacher if by_teacher else OptimalAttack(actor, teacher.epsilon, victim.obs_dim)
        seeds = episode_seeds(seed_base + round_ * settings.episodes, settings.episodes)
        visited = rollout(victim, task, seeds, adversary=attack, n_envs=n_envs, on_step=label)
        x = torch.as_tensor(np.concatenate(states))
        y = torch.as_tensor(np.concatenate(labels), dtype=torch.float32)
        actor.train()
        for _ in range(settings.iterations):
            batch = torch.randint(len(x), (settings.batch_size,), generator=generator)
            loss = ((torch.clamp(actor(x[batch]), -1.0, 1.0) - y[batch]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        actor.eval()
        records.append(
            {
                "round": round_,
                "states": len(x),
                "collected_under": "teacher" if by_teacher else "student",
                "return_while_collecting": float(visited.returns.mean()),
                "loss": loss.item(),
            }
        )
        print(f"[distill] round {round_}: {records[-1]}", flush=True)
    return records
