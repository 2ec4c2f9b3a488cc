"""Write the stage notebooks from the cell sources below (their one source of truth).

The notebooks are thin on purpose: a ``parameters`` cell for papermill, a few calls into ``ssmdp``,
a plot, and a few sentences for the reader. Run ``python tools/make_notebooks.py`` after editing.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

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
`metrics.json`, `curve.csv` and `curve.png`.""",
        ),
        (
            "parameters",
            'task = "Hopper-v5"\nparams_path = "params.yaml"\nout_dir = None  # default: data/<task>/victim',
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.config import load_params
from ssmdp.io import atomic_save
from ssmdp.victim_training import train_victim

params = load_params(params_path)
out = Path(out_dir or f"data/{task}/victim")
print(params.victim.model_dump())""",
        ),
        ("code", "metrics = train_victim(task, params, out)\nmetrics"),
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

A small scan (`adversary.scan` in params.yaml) trains several runs; each keeps its best checkpoint on
the `seeds.adversary_selection` episodes and the strongest run is kept. The table at the end is
measured on the 50 `seeds.evaluation` episodes: clean, uniform noise in the same ε-ball (a control),
and the Optimal Attack.

Artefacts (`data/<task>/adversary/`): `model.zip` (SB3 PPO, input x, action Box(−1, 1, d)),
`metrics.json`, `curve.csv`, `curve.png`.""",
        ),
        (
            "parameters",
            "\n".join(
                [
                    'task = "Hopper-v5"',
                    'params_path = "params.yaml"',
                    "victim_dir = None  # default: data/<task>/victim",
                    "out_dir = None  # default: data/<task>/adversary",
                ]
            ),
        ),
        (
            "code",
            """from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.adversary_training import train_adversary
from ssmdp.config import load_params
from ssmdp.io import atomic_save

params = load_params(params_path)
victim_dir = Path(victim_dir or f"data/{task}/victim")
out = Path(out_dir or f"data/{task}/adversary")
print("epsilon =", params.epsilon[task])
print(params.adversary.model_dump())""",
        ),
        ("code", "metrics = train_adversary(task, params, victim_dir, out)"),
        (
            "code",
            """pd.DataFrame(
    {k: metrics[k] for k in ("none", "random_attack", "optimal_attack")}
).T[["mean", "std", "attack_rate", "episodes"]]""",
        ),
        ("code", 'pd.DataFrame(metrics["scan"]).set_index("run")'),
        (
            "code",
            """curve = pd.read_csv(out / "curve.csv")
fig, ax = plt.subplots(figsize=(6, 3.5))
sns.lineplot(data=curve, x="timesteps", y="return_mean", hue="run", marker="o", ax=ax, palette="tab10")
ax.axhline(metrics["none"]["mean"], ls=":", c="k", label="clean (evaluation)")
ax.axhline(metrics["optimal_attack"]["mean"], ls="--", c="r", label="kept attack (evaluation)")
ax.set(title=f"{task}: victim return under h (selection episodes)", xlabel="adversary env steps",
       ylabel="victim return")
ax.legend(fontsize=8)
fig.tight_layout()
atomic_save(out / "curve.png", lambda p: fig.savefig(p, dpi=120, format="png"))""",
        ),
        (
            "md",
            """Lower is stronger. The random attack at the same ε is the control: if it hurt nearly as much
as h, the victim would simply be fragile rather than attacked.""",
        ),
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
