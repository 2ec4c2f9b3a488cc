"""Where the pipeline keeps its artefacts: ``data/<task>/<stage>/`` and the files one stage leaves
for another.

This is the package's one spelling of those paths. ``dvc.yaml`` must spell them too (DVC reads no
Python), and the notebooks' ``data_dir`` defaults name the same folder; ``tests/test_layout.py``
checks both against this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: The folder that holds one folder per task.
DATA = Path("data")

#: The per-task stages, each writing ``data/<task>/<stage>/``, in pipeline order.
STAGES = (
    "victim",
    "adversary",
    "sarsa",
    "tentative",
    "gate",
    "frontier",
    "evaluate",
    "rates",
    "burst_diagnostic",
    "sarsa_fits",
)

#: Files a later stage reads from an earlier one (the artefact files themselves — ``model.zip``,
#: ``normalizer.npz``, ``q.pt``, ``manifest.json`` — are :mod:`ssmdp.artefacts`'s).
BETA_FILE = "beta.json"  # tentative: the chosen β*
SWEEP_FILE = "sweep.csv"  # tentative: the β grid
SUMMARY_FILE = "summary.json"  # evaluate: every method's summary and timing gains
CURVES_FILE = "curves.csv"  # evaluate: the random-timing and β curves
POINTS_FILE = "points.csv"  # frontier: one point per attack cost


@dataclass(frozen=True)
class TaskDirs:
    """One task's stage folders under ``root`` (``data/<task>`` in the pipeline).

    Example::

        dirs = TaskDirs.of("Hopper-v5")
        Victim.load(dirs.victim, "Hopper-v5")  # data/Hopper-v5/victim
    """

    root: Path

    @classmethod
    def of(cls, task: str, data: str | Path = DATA) -> TaskDirs:
        """The folders of ``task`` under ``data``."""
        return cls(Path(data) / task)

    @property
    def victim(self) -> Path:
        return self.root / "victim"

    @property
    def adversary(self) -> Path:
        return self.root / "adversary"

    @property
    def sarsa(self) -> Path:
        return self.root / "sarsa"

    @property
    def tentative(self) -> Path:
        return self.root / "tentative"

    @property
    def gate(self) -> Path:
        return self.root / "gate"

    @property
    def frontier(self) -> Path:
        return self.root / "frontier"

    @property
    def evaluate(self) -> Path:
        return self.root / "evaluate"

    @property
    def rates(self) -> Path:
        return self.root / "rates"

    @property
    def burst_diagnostic(self) -> Path:
        return self.root / "burst_diagnostic"

    @property
    def sarsa_fits(self) -> Path:
        return self.root / "sarsa_fits"

    def sarsa_fit(self, fit: int) -> Path:
        """Q′ fit ``fit``: the ``sarsa`` stage's folder for fit 0, the ``sarsa_fits`` stage's others."""
        return self.sarsa if fit == 0 else self.sarsa_fits / "fits" / f"fit={fit}"
