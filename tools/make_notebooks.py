"""Write the stage notebooks from the cell sources below (their one source of truth).

The notebooks are thin on purpose: a ``parameters`` cell for papermill, a few calls into ``ssmdp``,
a plot, a few sentences for the reader, and a last cell that reads the result in a sentence computed
from the stage's metrics (``ssmdp.readings``). Run ``python tools/make_notebooks.py`` after editing.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

#: The last line of every ``parameters`` cell: ``ssmdp.stage`` passes the commit the stage runs at.
RAN_AT = 'ran_at_commit = "unknown"  # set by ssmdp.stage: the commit this notebook was executed at'


def task_parameters(*lines: str) -> tuple[str, str]:
    """The ``parameters`` cell of a per-task stage: the task, the params file, then ``lines``."""
    return ("parameters", "\n".join(['task = "Hopper-v5"', 'params_path = "params.yaml"', *lines, RAN_AT]))


#: What every stage notebook imports from ssmdp: the closing reading and the params loader.
OPENING_IMPORTS = ("from ssmdp import readings", "from ssmdp.config import load_params")


def opening(imports: str, setup: str) -> tuple[str, str]:
    """The opening code cell of every stage notebook, one pattern for all: ``Path``, the stage's
    ``imports`` (third-party, then ssmdp with :data:`OPENING_IMPORTS`, each group sorted as ruff
    sorts it), the params, then the stage's ``setup`` lines."""
    given = [line for line in imports.splitlines() if line.strip()]
    ours = sorted({*OPENING_IMPORTS, *(line for line in given if line.startswith("from ssmdp"))})
    theirs = [line for line in given if not line.startswith("from ssmdp")]
    theirs = sorted(line for line in theirs if line.startswith("import ")) + sorted(
        (line for line in theirs if line.startswith("from ")), key=str.lower
    )
    params = "\n".join(["params = load_params(params_path)", *setup.splitlines()])
    blocks = ["from pathlib import Path", "\n".join(theirs), "\n".join(ours), params]
    return ("code", "\n\n".join(block for block in blocks if block))


NOTEBOOKS: dict[str, list[tuple[str, str]]] = {
    "01_victim.ipynb": [
        (
            "md",
            """# Stage 1 — the victim π

SB3 PPO with VecNormalize (observations and rewards, clip 10) on one MuJoCo task. Every
`eval_every` steps the current policy, with the normalizer statistics it was trained with, is run
deterministically on the `seeds.victim_selection` episodes; the best checkpoint is kept. The natural
return below is measured afterwards on 50 `seeds.evaluation` episodes, which played no part in the
choice.

Artefacts (`data/<task>/victim/`): `model.zip` (SB3 PPO), `normalizer.npz` (the frozen statistics,
plain arrays), `manifest.json` (task, sizes, architecture, the files' sha256), `metrics.json`,
`curve.csv` and `curve.png`.

With `source.<task>: {atla: <file>}` in params.yaml nothing is trained: the victim embedded in Zhang
et al.'s released attack file is written in the same SB3 formats (`ssmdp.atla_import`), its "curve"
one point at 0 steps.""",
        ),
        task_parameters("out_dir = None  # default: data/<task>/victim", "dpi = 120"),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns
from ssmdp.atla_import import import_victim
from ssmdp.io import atomic_save
from ssmdp.victim_training import train_victim""",
            """out = Path(out_dir or f"data/{task}/victim")""",
        ),
        (
            "code",
            """source = params.source[task]
metrics = train_victim(task, params, out) if source == "train" else import_victim(task, params, source, out)
metrics""",
        ),
        (
            "code",
            """curve = pd.read_csv(out / "curve.csv")
fig, ax = plt.subplots(figsize=(6, 3.5))
sns.lineplot(data=curve, x="timesteps", y="return_mean", marker="o", ax=ax, label="selection episodes")
ax.axvline(metrics["best_timesteps"], ls="--", c="gray", label="kept checkpoint")
kept = f"{params.victim.final_episodes} evaluation episodes (kept)"
ax.axhline(metrics["return_mean"], ls=":", c="k", label=kept)
ax.set(title=f"{task} victim", xlabel="env steps", ylabel="deterministic return")
ax.legend(fontsize=8)
fig.tight_layout()
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))""",
        ),
        (
            "md",
            """The learning curve is noisy between checkpoints (PPO on MuJoCo is), which is why the kept
checkpoint is the best on the selection episodes rather than the last one.""",
        ),
        ("code", "print(readings.victim(task, metrics))"),
    ],
    "02_adversary.ipynb": [
        (
            "md",
            """# Stage 2 — the Optimal Attack h

The learned adversary of Zhang et al. (2021): PPO in the SA-MDP, whose observation is the victim's
normalized observation x, whose action a ∈ [−1, 1]^d becomes the perturbation δ = ε·clip(a, −1, 1),
and whose reward is −r. The victim is frozen and runs batched inside the environment.

A small scan (`adversary.scan.<task>` in params.yaml) trains several runs; each keeps its best
checkpoint on the `seeds.adversary_selection` episodes and the strongest run is kept. The table at the end is
measured on the 50 `seeds.evaluation` episodes: clean, uniform noise in the same ε-ball (a control),
and the Optimal Attack.

Artefacts (`data/<task>/adversary/`): `model.zip` (SB3 PPO, input x, action Box(−1, 1, d)),
`manifest.json` (its task, ε and the victim it attacks, by content hash), `metrics.json`,
`curve.csv`, `curve.png`.

With `source.<task>: {atla: <file>}` in params.yaml nothing is trained: the adversary of Zhang et
al.'s released attack file is written as an SB3 PPO (`ssmdp.atla_import`), checked to attack exactly
as the original; the victim stage must have imported the victim embedded in the same file.""",
        ),
        task_parameters(
            "victim_dir = None  # default: data/<task>/victim",
            "out_dir = None  # default: data/<task>/adversary",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns
from ssmdp.adversary_training import train_adversary
from ssmdp.atla_import import import_adversary
from ssmdp.io import atomic_save""",
            """victim_dir = Path(victim_dir or f"data/{task}/victim")
out = Path(out_dir or f"data/{task}/adversary")
print("epsilon =", params.epsilon[task])""",
        ),
        (
            "code",
            """source = params.source[task]
if source == "train":
    metrics = train_adversary(task, params, victim_dir, out)
else:
    metrics = import_adversary(task, params, source, victim_dir, out)""",
        ),
        (
            "code",
            """methods = ("none", "random_attack", "optimal_attack")
pd.DataFrame({k: metrics[k] for k in methods}).T[["mean", "std", "attack_rate", "episodes"]]""",
        ),
        ("code", 'pd.DataFrame(metrics["scan"]).set_index("run")'),
        (
            "code",
            """curve = pd.read_csv(out / "curve.csv")
fig, ax = plt.subplots(figsize=(6, 3.5))
sns.lineplot(data=curve, x="timesteps", y="return_mean", hue="run", marker="o", ax=ax, palette="tab10")
ax.axhline(metrics["none"]["mean"], ls=":", c="k", label="clean (evaluation)")
ax.axhline(metrics["optimal_attack"]["mean"], ls="--", c="r", label="kept attack (evaluation)")
ax.set(
    title=f"{task}: victim return under h (selection episodes)",
    xlabel="adversary env steps",
    ylabel="victim return",
)
ax.legend(fontsize=8)
fig.tight_layout()
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=dpi, format="png"));""",
        ),
        (
            "md",
            """Lower is stronger. The random attack at the same ε is the control: if it hurt nearly as much
as h, the victim would simply be fragile rather than attacked.""",
        ),
        ("code", "print(readings.adversary(task, metrics))"),
    ],
    "03_robust_sarsa.ipynb": [
        (
            "md",
            """# Stage 3 — Robust Sarsa Q′

Q′(x, a) estimates the clean victim's action values (Zhang et al. 2020): an MLP on the normalized
observation and the action, fitted with the target r + γ·Q′(x′, π(x′))·(1 − terminal), π(x′) being
the clean victim's deterministic next action, each transition paired with its own successor, plus
the robustness regularizer: the spread of Q′ over an L∞ ball around the action, bounded by interval
bound propagation, with the ball's radius ramped up from 0.

The Tentative Frame Attack compares Q′ at two actions, π(x) and π(x + δ), at states where attacks
happen, so the behaviour data covers both (`seeds.sarsa` episodes): the clean victim, the victim
sampling from its own Gaussian policy, and h applied at random steps for each rate of
`sarsa.attack_rates`. Q′ is judged where it is used: the timing signal (below) on
`seeds.sarsa_diagnostic` episodes under the Optimal Attack; and, labelled as such, its fit on
held-out clean episodes.

Artefacts (`data/<task>/sarsa/`): `q.pt` (state dict + sizes), `manifest.json`, `metrics.json`,
`timing.csv` (t(x) and G(x) of the diagnostic states) and `fit.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/ and adversary/",
            "out_dir = None  # default: data/<task>/sarsa",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
from ssmdp.io import atomic_save
from ssmdp.sarsa_training import train_sarsa""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "sarsa")""",
        ),
        (
            "code",
            """result = train_sarsa(task, params, data / "victim", data / "adversary", out)
result.metrics""",
        ),
        (
            "code",
            """history = pd.DataFrame(result.history)
m = result.metrics
fig, (a, b, c) = plt.subplots(1, 3, figsize=(14, 3.8))
for loss in ("td_loss", "robust_loss"):  # matplotlib, not DataFrame.plot: pandas 3 warns on logy
    a.plot(history["step"], history[loss], label=loss)
a.set(yscale="log", xlabel="step", title="fit")
a.legend()
b.scatter(result.timing.gap, result.timing.t, s=6, alpha=0.5)
b.set(
    xlabel="simulated one-step gap G(x)",
    ylabel="t(x) = Q′(x, π(x)) − Q′(x, π(x + δ))",
    title=f"timing signal under attack: Pearson {m['timing_signal']['pearson']:.2f}, "
    f"Spearman {m['timing_signal']['spearman']:.2f}",
)
c.scatter(result.heldout_returns, result.heldout_q, s=2, alpha=0.3)
c.set(
    xlabel="measured discounted return-to-go",
    ylabel="Q′(x, π(x))",
    title=f"on-policy fit (clean states): Pearson {m['on_policy_quality']['pearson']:.3f}",
)
for ax in (a, b, c):
    ax.title.set_fontsize(9)
fig.tight_layout()
atomic_save(out / "fit.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))""",
        ),
        (
            "md",
            """The middle panel is the one that matters for the Tentative Frame Attack: at states visited
under the Optimal Attack it compares t(x) with G(x), the simulated cost to the victim of one
attacked step there (return after π(x + δ) then the clean victim, against π(x) then the clean
victim; `sarsa.diagnostic`). The right panel is the fit on the victim's own clean states, which says
nothing about how Q′ varies with its action input.""",
        ),
        ("code", "print(readings.robust_sarsa(task, result.metrics))"),
    ],
    "04_tentative.ipynb": [
        (
            "md",
            """# Stage 4 — Tentative Frame Attack: the β sweep (Fig. 2) and β*

The gate attacks when t(x) = Q′(x, π(x)) − Q′(x, π(x + δ(x))) > β. The grid is **quantiles of t on
clean episodes** (`tentative.quantiles`), plus β = −∞ (every step: the Optimal Attack) and
β = +∞ (never: clean). Every point is `tentative.episodes` episodes on `seeds.search`; β* is chosen by
`tentative.rule` on these search episodes only, never on evaluation episodes.

Artefacts (`data/<task>/tentative/`): `sweep.csv`, `beta.json`, `sweep.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/, adversary/, sarsa/",
            "out_dir = None  # default: data/<task>/tentative",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import seaborn as sns
from ssmdp.io import atomic_save
from ssmdp.tentative import search_beta""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "tentative")""",
        ),
        ("code", "table, choice = search_beta(task, params, data, out)\nchoice"),
        ("code", "table"),
        (
            "code",
            """finite = table[table["beta"].abs() != float("inf")]
fig, ax = plt.subplots(figsize=(5, 3.5))
sns.lineplot(data=finite, x="attack_rate", y="return_mean", marker="o", ax=ax, label="TFA, β grid")
ax.axhline(choice["search_clean_return"], ls=":", c="k", label="clean (β = +∞)")
ax.axhline(choice["search_optimal_attack_return"], ls="--", c="r", label="Optimal Attack (β = −∞)")
ax.scatter(
    [choice["attack_rate"]],
    [choice["return_mean"]],
    s=120,
    marker="*",
    c="gold",
    zorder=5,
    edgecolor="k",
    label="β*",
)
ax.set(title=f"{task} (search episodes)", xlabel="fraction of attacked steps", ylabel="return")
ax.legend(fontsize=7)
fig.tight_layout()
atomic_save(out / "sweep.png", lambda p: fig.savefig(p, dpi=dpi, format="png"));""",
        ),
        ("code", "print(readings.tentative(task, choice))"),
    ],
    "05_gate.ipynb": [
        (
            "md",
            """# Stage 5 — Optimal Frame Attack: a PPO gate in the SS-MDP

The SS-MDP of Lemma 1: the victim π and the Optimal Attack h are fixed; the gate observes x and
chooses g ∈ {0, 1}; the victim acts on x + g·δ(x); the gate's reward is −r − λ·g (λ =
`gate.attack_cost`, 0 in the paper). A gate that always attacks is exactly the Optimal Attack, so
training starts there (P(g = 1) = `gate.init_attack_prob`) and keeps the best checkpoint on
`seeds.gate_selection` episodes — the start included, so the kept gate is never weaker than the start
on those episodes.

Artefacts (`data/<task>/gate/`): `model.zip` (SB3 PPO, Discrete(2)), `manifest.json` (the
victim and the adversary it gates, by content hash), `metrics.json`, `curve.csv`, `curve.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/ and adversary/",
            "out_dir = None  # default: data/<task>/gate",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
from ssmdp.gate_training import train_gate
from ssmdp.io import atomic_save""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "gate")""",
        ),
        ("code", 'metrics = train_gate(task, params, data / "victim", data / "adversary", out)\nmetrics'),
        (
            "code",
            """curve = pd.read_csv(out / "curve.csv")
fig, a = plt.subplots(figsize=(6, 3.5))
a.plot(curve["timesteps"], curve["return_mean"], "o-", label="victim return")
a.axvline(metrics["best_timesteps"], ls="--", c="gray", label="kept")
a.set(xlabel="gate env steps", ylabel="victim return (selection episodes)", title=f"{task} gate")
b = a.twinx()
b.plot(curve["timesteps"], curve["attack_rate"], "s:", c="tab:red", label="attack rate")
b.set(ylabel="attack rate", ylim=(0, 1.05))
fig.legend(fontsize=7, loc="upper right")
fig.tight_layout()
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=dpi, format="png"));""",
        ),
        ("code", "print(readings.gate(task, metrics))"),
    ],
    "07_frontier.ipynb": [
        (
            "md",
            """# Stage 7 — the Optimal Frame Attack's frontier over the attack cost λ

The SS-MDP's reward −r − λ·g charges λ per attacked step, so a larger λ makes the gate attack less
often. For each λ of `gate.frontier.attack_costs` and each PPO seed of `gate.frontier.train_seeds`,
a gate is trained for `gate.frontier.timesteps` steps — from the start `gate.frontier.start` names:
Table 1's gate (λ = 0) or the untrained gate (≈ always attack) — and kept at its best on
`gate.frontier.selection_episodes` of the `seeds.gate_selection` episodes by the λ objective, the
start included, then evaluated on the evaluation episodes. The runs execute as Ray tasks: \
every core here, or the cluster at
`RAY_ADDRESS`; each is seeded, so where it ran changes nothing.

Each λ's point is the mean over seeds × episodes with rliable's 95 % CI. Its timing gain pairs each
run, episode by episode, with random timing at that run's own attack rate (seeds of one λ may settle
at different rates, and the random-timing curve bends, so a control at their mean rate would not be
"the same rate" for any of them).

Artefacts (`data/<task>/frontier/`): `points.csv`, `runs.csv`, `episodes.csv`, `gates/<run>/`
(each run's gate artefact), `frontier.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/ and adversary/",
            "out_dir = None  # default: data/<task>/frontier",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
from ssmdp.frontier import frontier_task
from ssmdp.io import atomic_save""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "frontier")""",
        ),
        ("code", "points = frontier_task(task, params, data, out)\npoints"),
        (
            "code",
            """runs = pd.read_csv(out / "runs.csv")
fig, ax = plt.subplots(figsize=(6, 3.8))
ax.scatter(runs["attack_rate"], runs["return_mean"], s=12, c="tab:green", alpha=0.5, label="one run (seed)")
ax.errorbar(
    points["attack_rate"],
    points["return_mean"],
    yerr=[points["return_mean"] - points["ci_low"], points["ci_high"] - points["return_mean"]],
    fmt="*",
    ms=11,
    c="tab:green",
    label="OFA at λ (95 % CI)",
)
ax.scatter(
    runs["attack_rate"],
    runs["random_return_mean"],
    s=12,
    marker="o",
    c="tab:gray",
    label="random timing at that run's rate",
)
for _, r in points.iterrows():
    ax.annotate(
        f"λ={r['attack_cost']:g}",
        (r["attack_rate"], r["return_mean"]),
        fontsize=7,
        xytext=(4, 4),
        textcoords="offset points",
    )
ax.set(xlabel="attack rate", ylabel="return (evaluation episodes)", title=f"{task}: OFA frontier")
ax.legend(fontsize=7)
fig.tight_layout()
atomic_save(out / "frontier.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))""",
        ),
        ("code", "print(readings.frontier(task, points))"),
    ],
    "06_evaluate.ipynb": [
        (
            "md",
            """# Stage 6 — evaluation, with random timing as the control

Every method on the same `evaluate.episodes` episodes of `seeds.evaluation` — used by nothing else
— through the one rollout loop: `none`, `optimal_attack` (h every step), `tentative_frame` (h when
t(x) > β*), `optimal_frame` (h when the learned gate says so), and for each frame attack its
control, h at random steps with the probability that frame attack attacked with
(`random_at_tentative_frame`, `random_at_optimal_frame`). A frame attack's *timing gain* is its
return minus its control's, paired per episode: negative means its choice of steps does more
damage than chance at the same attack rate.

Beside them, on the same episodes, the rate–damage curves of Fig. 2: random timing over
`evaluate.random_rates` and the Tentative Frame Attack over its search's β grid.

Artefacts (`data/<task>/evaluate/`): `episodes.csv` (one row per method and episode),
`curves.csv`, `summary.json` (`methods` and `timing_gain`), `returns.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>",
            "out_dir = None  # default: data/<task>/evaluate",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns
from IPython.display import display
from ssmdp.evaluate import evaluate_task
from ssmdp.io import atomic_save""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "evaluate")""",
        ),
        (
            "code",
            """episodes, summary = evaluate_task(task, params, data, out)
display(pd.DataFrame(summary["methods"]).T)
pd.DataFrame(summary["timing_gain"]).T""",
        ),
        (
            "code",
            """fig, ax = plt.subplots(figsize=(8, 3.5))
sns.boxplot(data=episodes, x="method", y="return", ax=ax)
ax.set(title=f"{task}: return per episode ({params.evaluate.episodes} episodes)", xlabel="")
ax.tick_params(axis="x", labelrotation=20, labelsize=7)
fig.tight_layout()
atomic_save(out / "returns.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))""",
        ),
        ("code", "print(readings.evaluate(task, summary))"),
    ],
    "09_rates.ipynb": [
        (
            "md",
            """# Stage 9 — every timing method at common target attack rates

For each target rate ρ of `rates.targets`, on the same `seeds.evaluation` episodes:

- **TFA**: attack when t(x) = Q′(x, π(x)) − Q′(x, π(x + δ)) > β, and **action deviation**: attack
  when ‖π(x + δ) − π(x)‖₂ > β (no Q′) — β bisected until the rate on `seeds.search` episodes meets ρ;
- **OFA**: a rate-targeted gate per seed of `rates.gate.train_seeds`. It observes x, δ(x) and the
  centred Q-gap (t(x) − β_ρ)/s, starts as a behaviour clone of the TFA at β_ρ (`seeds.clone`
  episodes), trains with PPO in the SS-MDP with the attack cost λ adapted by dual ascent on the
  rollout's rate, and keeps the checkpoint with the lowest selection return among those whose
  selection rate meets ρ (`rates.tolerance`).

Every run is paired, episode by episode, with two controls at its own evaluation rate: i.i.d. random
timing, and burst-matched random timing (a two-state Markov gate with the run's mean burst length,
measured on `rates.burst_episodes` selection episodes). CIs are at the seed level: a two-stage
bootstrap (seeds, then episodes within a seed) and, with several seeds, a t interval over the
per-seed means; a verdict needs both to agree. Runs execute as Ray tasks (`RAY_ADDRESS`: a cluster).

Artefacts (`data/<task>/rates/`): `thresholds.json` (β per method and rate, each gate's training
record), `episodes.csv`, `points.csv`, `comparisons.csv` (OFA − TFA, OFA − action deviation),
`gates/<run>/`, `rates.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/, adversary/ and sarsa/",
            "out_dir = None  # default: data/<task>/rates",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display
from ssmdp.io import atomic_save
from ssmdp.rates import COMPARISONS_FILE, EPISODES_FILE, rates_task""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "rates")
points = rates_task(task, params, data, out)
comparisons = pd.read_csv(out / COMPARISONS_FILE)
shown = "method target_rate attack_rate return_mean ci_low ci_high iid_gain iid_verdict burst_gain"
display(points[[*shown.split(), "burst_verdict", "mean_burst", "fall_rate"]].round(3))
versus = comparisons.drop(columns=["per_seed", "p_more_damage"]).set_index(["comparison", "target_rate"])
display(versus.round(1))  # the index keeps ρ = 0.05 as it is""",
        ),
        (
            "code",
            """episodes = pd.read_csv(out / EPISODES_FILE)
per_seed = episodes.groupby(["method", "target_rate", "seed"], as_index=False)[
    ["attack_rate", "return", "iid_return", "burst_return"]
].mean()
colors = {"tentative_frame": "tab:blue", "action_deviation": "tab:orange", "optimal_frame": "tab:green"}
fig, ax = plt.subplots(figsize=(6.5, 4))
for method, c in colors.items():
    p, s = points[points["method"] == method], per_seed[per_seed["method"] == method]
    ax.scatter(s["attack_rate"], s["return"], s=10, color=c, alpha=0.4)
    yerr = [p["return_mean"] - p["ci_low"], p["ci_high"] - p["return_mean"]]
    ax.errorbar(p["attack_rate"], p["return_mean"], yerr=yerr, fmt="o-", ms=5, color=c, label=method)
controls = per_seed.groupby("target_rate")[["attack_rate", "iid_return", "burst_return"]].mean()
ax.plot(controls["attack_rate"], controls["iid_return"], "x--", color="gray", label="i.i.d. random")
ax.plot(controls["attack_rate"], controls["burst_return"], "+:", color="black", label="burst-matched random")
ax.set(xlabel="attack rate (evaluation episodes)", ylabel="return", title=f"{task}: timing at common rates")
ax.legend(fontsize=7)
fig.tight_layout()
atomic_save(out / "rates.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))
plt.show()""",
        ),
        (
            "code",
            "display(Markdown(readings.rates_per_target(points, comparisons)))",
        ),
        ("code", "print(readings.rates(task, points, comparisons))"),
    ],
    "10_burst_diagnostic.ipynb": [
        (
            "md",
            """# Stage 10 — does t(x) pick the states where attacking makes the victim fall?

At states where the TFA decides — `burst_diagnostic.states` drawn from `burst_diagnostic.episodes`
`seeds.sarsa_diagnostic` episodes, half run under the TFA at β*, half clean — two branches start from
the MuJoCo state: attack for k steps (`burst_diagnostic.bursts`) or not, then both go on as the TFA.
The target is "the burst branch falls within H steps (`burst_diagnostic.horizons`) and the other
does not"; the diagnostic is t(x)'s ROC AUC for it, with the burst's mean return loss in t's top 5 %
of states against the rest. Every branch is recomputed with the solver's warm start zeroed: the
Spearman correlation of the two computations' losses says whether the target reproduces.

Artefacts (`data/<task>/burst_diagnostic/`): `summary.csv` (one row per k and H), `states.csv`,
`auc.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/, adversary/, sarsa/ and tentative/",
            "out_dir = None  # default: data/<task>/burst_diagnostic",
            "dpi = 120",
        ),
        opening(
            """import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display
from ssmdp.burst_diagnostic import MIN_POSITIVES, burst_diagnostic_task
from ssmdp.io import atomic_save""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "burst_diagnostic")
summary = burst_diagnostic_task(task, params, data, out)
display(summary.round(3))""",
        ),
        (
            "code",
            """states = pd.read_csv(out / "states.csv")
fig, axes = plt.subplots(1, len(summary), figsize=(3.2 * len(summary), 3), squeeze=False)
for ax, row in zip(axes[0], summary.itertuples(), strict=True):
    d = states[(states["burst"] == row.burst) & (states["horizon"] == row.horizon)]
    ax.scatter(d["t"], d["loss"], s=8, c=d["target"].map({True: "tab:red", False: "tab:gray"}))
    ax.set(title=f"k={row.burst}, H={row.horizon}: AUC {row.auc:.2f}", xlabel="t(x)", ylabel="return lost")
fig.tight_layout()
atomic_save(out / "auc.png", lambda p: fig.savefig(p, dpi=dpi, format="png"))
plt.show()""",
        ),
        (
            "code",
            """lines = [
    f"- k = {r.burst}, H = {r.horizon}: {r.positives} of {r.states} states are targets; AUC {r.auc:.2f}; "
    f"return lost {r.loss_top5:,.1f} in t's top 5 % against {r.loss_rest:,.1f} elsewhere; "
    f"reproduces at Spearman {r.reproducibility_spearman:.3f}"
    for r in summary.itertuples()
]
display(Markdown("**Reading.**\\n\\n" + "\\n".join(lines)))""",
        ),
        ("code", "print(readings.burst_diagnostic(task, summary, MIN_POSITIVES))"),
    ],
    "11_sarsa_fits.ipynb": [
        (
            "md",
            """# Stage 11 — the TFA over several Q′ fits

Fit 0 is the `sarsa` stage's Q′, which every other stage uses. Each fit k of `sarsa_fits.fits` is the
same fit with its seed `seeds.train + k` (network init and minibatch order): the same settings, the
same behaviour episodes (collected once here). For every fit and every target of `rates.targets`, as
the rates stage does for fit 0: β bisected to the rate on `seeds.search` episodes, then the TFA on the
`seeds.evaluation` episodes beside i.i.d. and burst-matched random timing at its rate. The report
pools the fits with fit 0, so the TFA's rows carry a CI over fits, then episodes.

Each fit also scores the burst diagnostic's states, drawn and branched here as stage 10 does (fit
0's TFA at β*, so one set of targets for every fit): t(x)'s AUC where a cell has at least 20
positives, and its Spearman correlation with the return the burst costs everywhere.

Artefacts (`data/<task>/sarsa_fits/`): `fits/fit=<k>/` (as `sarsa/`: `q.pt`, `manifest.json`,
`timing.csv`, `metrics.json`), `thresholds.json`, `episodes.csv`, `diagnostic.csv`, `metrics.json`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/, adversary/, sarsa/, tentative/, rates/",
            "out_dir = None  # default: data/<task>/sarsa_fits",
        ),
        opening(
            """from IPython.display import Markdown, display
from ssmdp.layout import TaskDirs
from ssmdp.sarsa_fits import sarsa_fits_task, tfa_returns_by_fit""",
            """data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "sarsa_fits")
diagnostic = sarsa_fits_task(task, params, data, out)
display(diagnostic.round(3))""",
        ),
        (
            "code",
            """by_fit = tfa_returns_by_fit(TaskDirs(data), out)
display(by_fit.round(3))
display(Markdown(readings.sarsa_fits_per_rate(by_fit)))""",
        ),
        ("code", "print(readings.sarsa_fits(task, diagnostic, by_fit))"),
    ],
    "08_report.ipynb": [
        (
            "md",
            """# Stage 8 — Table 1, the timing gains and Fig. 2

Across all tasks: the paper's Table 1 layout (mean ± std over the evaluation episodes, each attack
with its attack rate, the paper's own numbers beside ours where it has the task) with the
random-timing control of each frame attack; the timing gains (each frame attack minus random timing
at its own rate, paired per episode, with rliable's 95 % CIs); and Fig. 2, the rate–damage frontier
(return vs. attack rate: random timing and the TFA β sweep as curves with their CIs, OFA and TFA at
β* as points, OA at rate 1, the clean victim at 0), all on the evaluation episodes.

Artefacts: `results/table1.{md,csv}`, `results/timing_gain.{md,csv}`, `results/frontier.csv`,
`results/fig2.png`, `results/metrics.json`.""",
        ),
        ("parameters", f'params_path = "params.yaml"\nresults_dir = "results"\n{RAN_AT}'),
        opening(
            """from IPython.display import Markdown, display
from ssmdp.io import read_json
from ssmdp.report import write_report""",
            """table_md, gains_md, fig = write_report(
    params, Path("data"), Path(results_dir), Path("references/paper_table1.csv")
)
# The figure is shown below this cell's tables (the inline backend displays it once).
display(Markdown(table_md))
display(Markdown(gains_md))""",
        ),
        (
            "md",
            """## Every timing method at common target rates

The rates stage's result on each task of `rates.tasks`: the TFA, action-deviation timing and the
rate-targeted OFA gates (per-seed points beside the mean), each against i.i.d. and burst-matched
random timing at its own rate, and the OFA against the TFA at the same target, paired by episode.
Artefacts: `results/rates.md`, `results/rates.csv`, `results/rates_comparisons.csv`,
`results/fig_rates.png`.""",
        ),
        (
            "code",
            """from ssmdp.rates_report import write_rates_report

rates_md, rates_fig = write_rates_report(params, Path("data"), Path(results_dir))
display(Markdown(rates_md))""",
        ),
        (
            "code",
            """import pandas as pd

points = pd.read_csv(Path(results_dir) / "rates.csv")
versus = pd.read_csv(Path(results_dir) / "rates_comparisons.csv")
display(Markdown(readings.rates_overall(points, versus)))""",
        ),
        (
            "md",
            """## Does t(x) pick the states where attacking makes the victim fall?

The burst diagnostic of each task of `burst_diagnostic.tasks` (`data/<task>/burst_diagnostic/`):
t(x)'s ROC AUC for "a k-step burst here makes the victim fall within H steps, and no burst does
not", with the continuation as the TFA, and whether that target reproduces; then each Q′ fit of
`sarsa_fits` scored on the same states (`data/<task>/sarsa_fits/diagnostic.csv`).
Artefact: `results/burst_diagnostic.md`.""",
        ),
        (
            "code",
            """from ssmdp.diagnostic_report import write_burst_diagnostic_report

display(Markdown(write_burst_diagnostic_report(params, Path("data"), Path(results_dir))))""",
        ),
        ("code", 'print(readings.report(read_json(Path(results_dir) / "metrics.json"), versus))'),
    ],
}


def build(cells: list[tuple[str, str]]) -> nbformat.NotebookNode:
    nb = new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for kind, src in cells:
        if kind == "md":
            nb.cells.append(new_markdown_cell(src))
        else:
            cell = new_code_cell(src)
            if kind == "parameters":
                cell.metadata["tags"] = ["parameters"]
            nb.cells.append(cell)
    for i, cell in enumerate(nb.cells):
        cell["id"] = f"cell-{i}"  # stable ids: regenerating leaves unchanged notebooks byte-identical
    return nb


def main() -> None:
    root = Path(__file__).resolve().parent.parent / "notebooks"
    root.mkdir(exist_ok=True)
    for name, cells in NOTEBOOKS.items():
        nbformat.write(build(cells), root / name)
        print("wrote", root / name)


if __name__ == "__main__":
    main()
