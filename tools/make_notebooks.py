"""Write the stage notebooks from the cell sources below (their one source of truth).

The notebooks are thin on purpose: a ``parameters`` cell for papermill, a few calls into ``ssmdp``,
a plot, and a few sentences for the reader. Run ``python tools/make_notebooks.py`` after editing.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook


def task_parameters(*lines: str) -> tuple[str, str]:
    """The ``parameters`` cell of a per-task stage: the task, the params file, then ``lines``."""
    return ("parameters", "\n".join(['task = "Hopper-v5"', 'params_path = "params.yaml"', *lines]))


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

Artefacts (`data/<task>/victim/`): `model.zip` (SB3 PPO), `vecnormalize.pkl` (frozen statistics),
`metrics.json`, `curve.csv` and `curve.png`.

With `source.<task>: {atla: <file>}` in params.yaml nothing is trained: the victim embedded in Zhang
et al.'s released attack file is written in the same SB3 formats (`ssmdp.atla_import`), its "curve"
one point at 0 steps.""",
        ),
        task_parameters("out_dir = None  # default: data/<task>/victim"),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.atla_import import import_victim
from ssmdp.config import load_params
from ssmdp.io import atomic_save
from ssmdp.victim_training import train_victim

params = load_params(params_path)
out = Path(out_dir or f"data/{task}/victim")
print(params.victim.model_dump())""",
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
ax.axhline(metrics["return_mean"], ls=":", c="k", label="50 evaluation episodes (kept)")
ax.set(title=f"{task} victim", xlabel="env steps", ylabel="deterministic return")
ax.legend(fontsize=8)
fig.tight_layout()
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=120, format="png"))""",
        ),
        (
            "md",
            """The learning curve is noisy between checkpoints (PPO on MuJoCo is), which is why the kept
checkpoint is the best on the selection episodes rather than the last one.""",
        ),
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
`metrics.json`, `curve.csv`, `curve.png`.

With `source.<task>: {atla: <file>}` in params.yaml nothing is trained: the adversary of Zhang et
al.'s released attack file is written as an SB3 PPO (`ssmdp.atla_import`), checked to attack exactly
as the original; the victim stage must have imported the victim embedded in the same file.""",
        ),
        task_parameters(
            "victim_dir = None  # default: data/<task>/victim",
            "out_dir = None  # default: data/<task>/adversary",
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.adversary_training import train_adversary
from ssmdp.atla_import import import_adversary
from ssmdp.config import load_params
from ssmdp.io import atomic_save

params = load_params(params_path)
victim_dir = Path(victim_dir or f"data/{task}/victim")
out = Path(out_dir or f"data/{task}/adversary")
print("epsilon =", params.epsilon[task])
print(params.adversary.model_dump())""",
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
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=120, format="png"));""",
        ),
        (
            "md",
            """Lower is stronger. The random attack at the same ε is the control: if it hurt nearly as much
as h, the victim would simply be fragile rather than attacked.""",
        ),
    ],
    "03_robust_sarsa.ipynb": [
        (
            "md",
            """# Stage 3 — Robust Sarsa Q′

Q′(x, a) estimates the victim's own action values (Zhang et al. 2020): an MLP on the normalized
observation and the action, fitted on the victim's clean transitions (`seeds.sarsa` episodes) with
the Sarsa target r + γ·Q′(x′, π(x′))·(1 − terminal) — each transition paired with its own successor —
plus the robustness regularizer: the spread of Q′ over an L∞ ball around the action, bounded by
interval bound propagation, with the ball's radius ramped up from 0.

How good Q′ is, not only its loss: on held-out episodes, the correlation between Q′(x, π(x)) and the
measured discounted return-to-go.

Artefacts (`data/<task>/sarsa/`): `q.pt` (state dict + sizes), `metrics.json`.""",
        ),
        task_parameters(
            "victim_dir = None  # default: data/<task>/victim", "out_dir = None  # default: data/<task>/sarsa"
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from ssmdp.config import load_params
from ssmdp.io import atomic_save
from ssmdp.sarsa_training import train_sarsa

params = load_params(params_path)
out = Path(out_dir or f"data/{task}/sarsa")
print(params.sarsa.model_dump())""",
        ),
        (
            "code",
            """result = train_sarsa(task, params, Path(victim_dir or f"data/{task}/victim"), out)
result.metrics""",
        ),
        (
            "code",
            """history = pd.DataFrame(result.history)
fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
history.plot(x="step", y=["td_loss", "robust_loss"], logy=True, ax=a, title="fit")
b.scatter(result.heldout_returns, result.heldout_q, s=2, alpha=0.3)
b.set(
    xlabel="measured discounted return-to-go",
    ylabel="Q′(x, π(x))",
    title=f"held-out episodes: Pearson {result.metrics['quality']['pearson']:.3f}",
)
fig.tight_layout()
atomic_save(out / "fit.png", lambda p: fig.savefig(p, dpi=120, format="png"));""",
        ),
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
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import seaborn as sns

from ssmdp.config import load_params
from ssmdp.io import atomic_save
from ssmdp.tentative import search_beta

params = load_params(params_path)
data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "tentative")
print(params.tentative.model_dump())""",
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
atomic_save(out / "sweep.png", lambda p: fig.savefig(p, dpi=120, format="png"));""",
        ),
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

Artefacts (`data/<task>/gate/`): `model.zip` (SB3 PPO, Discrete(2)), `metrics.json`, `curve.csv`,
`curve.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>; reads victim/ and adversary/",
            "out_dir = None  # default: data/<task>/gate",
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from ssmdp.config import load_params
from ssmdp.gate_training import train_gate
from ssmdp.io import atomic_save

params = load_params(params_path)
data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "gate")
print(params.gate.model_dump())""",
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
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=120, format="png"));""",
        ),
    ],
    "06_evaluate.ipynb": [
        (
            "md",
            """# Stage 6 — evaluation

Every method on the same `evaluate.episodes` episodes of `seeds.evaluation` — used by nothing else
— through the one rollout loop: `none`, `optimal_attack` (h every step), `tentative_frame` (h when
t(x) > β*), `optimal_frame` (h when the learned gate says so).

Artefacts (`data/<task>/evaluate/`): `episodes.csv` (one row per method and episode),
`summary.json` (`{method: {mean, std, attack_rate, episodes}}`), `returns.png`.""",
        ),
        task_parameters(
            "data_dir = None  # default: data/<task>", "out_dir = None  # default: data/<task>/evaluate"
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.config import load_params
from ssmdp.evaluate import evaluate_task
from ssmdp.io import atomic_save

params = load_params(params_path)
data = Path(data_dir or f"data/{task}")
out = Path(out_dir or data / "evaluate")""",
        ),
        ("code", "episodes, summary = evaluate_task(task, params, data, out)\npd.DataFrame(summary).T"),
        (
            "code",
            """fig, ax = plt.subplots(figsize=(6, 3.5))
sns.boxplot(data=episodes, x="method", y="return", ax=ax)
ax.set(title=f"{task}: return per episode", xlabel="")
fig.tight_layout()
atomic_save(out / "returns.png", lambda p: fig.savefig(p, dpi=120, format="png"));""",
        ),
    ],
    "07_report.ipynb": [
        (
            "md",
            """# Stage 7 — Table 1 and Fig. 2

Across all tasks: the paper's Table 1 layout (mean ± std over the evaluation episodes, each attack
with its attack rate, the paper's own numbers beside ours where it has the task) and Fig. 2 (return
vs. fraction of attacked steps: the TFA β sweep on search episodes as a curve, OA / TFA at β* / OFA
on evaluation episodes as points, the clean return as a line).

Artefacts: `results/table1.md`, `results/table1.csv`, `results/fig2.png`, `results/metrics.json`.""",
        ),
        ("parameters", 'params_path = "params.yaml"\nresults_dir = "results"'),
        (
            "code",
            """from pathlib import Path

from IPython.display import Markdown, display

from ssmdp.config import load_params
from ssmdp.report import write_report

params = load_params(params_path)
table_md, fig = write_report(params, Path("data"), Path(results_dir), Path("references/paper_table1.csv"))
display(Markdown(table_md))""",
        ),
        ("code", "fig"),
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
