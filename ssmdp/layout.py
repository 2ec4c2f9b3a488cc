"""Where the pipeline keeps its artefacts: ``data/<task>/<stage>/``, ``results/``, ``executed/``, and
the name of every file a stage writes or reads.

This is the package's one spelling of those paths: no other module of ``ssmdp/``, ``benchmarks/`` or
``tools/`` spells an artefact's file name or a stage's folder (``tests/test_layout.py`` scans them).
``dvc.yaml`` must spell them too (DVC reads no Python), and the notebooks' ``data_dir`` defaults name
the same folder; ``tests/test_layout.py`` checks both against this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import overload

#: The folder that holds one folder per task.
DATA = Path("data")
#: The executed notebooks, ``executed/<task>/<notebook>`` (the report's ``executed/<notebook>``).
EXECUTED = Path("executed")
#: The report's tables and figures.
RESULTS = Path("results")
#: What the pipeline reads and no stage writes: the paper's numbers, the ATLA release's checksums.
REFERENCES = Path("references")

#: The pipeline's definition, its settings and DVC's record of a run.
PARAMS_FILE = "params.yaml"
DVC_YAML = "dvc.yaml"
DVC_LOCK = "dvc.lock"

#: The files of the stage folders. A name several stages use is spelled once: each stage's folder
#: tells its file apart.
MODEL_FILE = "model.zip"  # victim, adversary, gate, rate gates: SB3's save
NORMALIZER_FILE = "normalizer.npz"  # victim: the observation normalizer
MANIFEST_FILE = "manifest.json"  # victim, adversary, sarsa, gate, rate gates (ssmdp.artefacts)
Q_FILE = "q.pt"  # sarsa, sarsa_fits/fits/fit=<k>: the Q′ network
METRICS_FILE = "metrics.json"  # most stages' metrics, and the report's
CURVE_FILE = "curve.csv"  # victim, adversary, gate, rate gates: the training curve
TIMING_FILE = "timing.csv"  # sarsa: the Q′ timing signal
BETA_FILE = "beta.json"  # tentative: the chosen β*
SWEEP_FILE = "sweep.csv"  # tentative: the β grid
SUMMARY_FILE = "summary.json"  # evaluate: every method's summary and timing gains
CURVES_FILE = "curves.csv"  # evaluate: the random-timing and β curves
EPISODES_FILE = "episodes.csv"  # evaluate, frontier, rates, sarsa_fits: one row per episode
RUNS_FILE = "runs.csv"  # frontier, the rate-gate pilot: one row per gate run
POINTS_FILE = "points.csv"  # frontier: one point per attack cost; rates: one per method and rate
THRESHOLDS_FILE = "thresholds.json"  # rates, sarsa_fits: β per target rate
COMPARISONS_FILE = "comparisons.csv"  # rates: the paired method differences
COSTS_FILE = "costs.csv"  # rate gates: the attack-cost search
VARIANTS_FILE = "variants.csv"  # the rate-gate pilot: one row per variant
DIAGNOSTIC_SUMMARY_FILE = "summary.csv"  # burst_diagnostic: the AUC per (burst, horizon)
STATES_FILE = "states.csv"  # burst_diagnostic: one row per target state
DIAGNOSTIC_FILE = "diagnostic.csv"  # sarsa_fits: every fit's Q′ diagnostic
#: What a stage's Ray workers print, beside its outs (hidden: git and DVC ignore ``data/**/.*``).
WORKER_LOG = ".ray-workers.log"
#: Sub-folders of stage folders.
GATES_DIR = "gates"  # frontier, rates: one folder per gate run
FITS_DIR = "fits"  # sarsa_fits: one folder per Q′ fit

#: The report's files under ``results/`` (and its ``metrics.json``).
TABLE1_MD = "table1.md"
TABLE1_CSV = "table1.csv"
TIMING_GAIN_MD = "timing_gain.md"
TIMING_GAIN_CSV = "timing_gain.csv"
FRONTIER_CSV = "frontier.csv"
FIG2_FILE = "fig2.png"
RATES_MD = "rates.md"
RATES_CSV = "rates.csv"
RATES_COMPARISONS_CSV = "rates_comparisons.csv"
FIG_RATES_FILE = "fig_rates.png"
BURST_DIAGNOSTIC_MD = "burst_diagnostic.md"
#: The report's files, in the order it writes them.
REPORT_FILES = (TABLE1_MD, TABLE1_CSV, TIMING_GAIN_MD, TIMING_GAIN_CSV, FRONTIER_CSV, FIG2_FILE)
#: ``ssmdp.paper_victims``'s record of the pipeline on the paper's victims, and its table.
PAPER_VICTIMS_DIR = "paper_victims"
PAPER_VICTIMS_CSV = "paper_victims.csv"
#: The paper's Table 1, under ``references/``.
PAPER_TABLE1_FILE = "paper_table1.csv"

#: ``benchmarks/``'s report (not a pipeline artefact): its JSON, a partial one while it runs, and
#: its markdown.
BENCHMARK_JSON = "results.json"
BENCHMARK_PARTIAL_JSON = "results.partial.json"
BENCHMARK_MD = "results.md"


def rate_gate_run(target_rate: float, seed: int) -> str:
    """The folder of one rate gate run under ``rates/gates/``."""
    return f"rate={target_rate:g}-seed={seed}"


def frontier_run(attack_cost: float, seed: int) -> str:
    """The folder of one gate run under ``frontier/gates/``."""
    return f"lambda={attack_cost:g}-seed={seed}"


class _StageFolder:
    """A per-task stage's folder, ``root/<the attribute's name>``, as an attribute of :class:`TaskDirs`."""

    name: str

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, dirs: None, owner: type | None = None) -> _StageFolder: ...
    @overload
    def __get__(self, dirs: TaskDirs, owner: type | None = None) -> Path: ...
    def __get__(self, dirs: TaskDirs | None, owner: type | None = None) -> Path | _StageFolder:
        return self if dirs is None else dirs.root / self.name


@dataclass(frozen=True)
class TaskDirs:
    """One task's stage folders under ``root`` (``data/<task>`` in the pipeline).

    Each attribute below is a per-task stage, in pipeline order, and its folder's name
    (:data:`STAGES`).

    Example::

        dirs = TaskDirs.of("Hopper-v5")
        Victim.load(dirs.victim, "Hopper-v5")  # data/Hopper-v5/victim
    """

    root: Path

    victim = _StageFolder()
    adversary = _StageFolder()
    sarsa = _StageFolder()
    tentative = _StageFolder()
    gate = _StageFolder()
    frontier = _StageFolder()
    evaluate = _StageFolder()
    rates = _StageFolder()
    burst_diagnostic = _StageFolder()
    sarsa_fits = _StageFolder()

    @classmethod
    def of(cls, task: str, data: str | Path = DATA) -> TaskDirs:
        """The folders of ``task`` under ``data``."""
        return cls(Path(data) / task)

    def sarsa_fit(self, fit: int) -> Path:
        """Q′ fit ``fit``: the ``sarsa`` stage's folder for fit 0, the ``sarsa_fits`` stage's others."""
        return self.sarsa if fit == 0 else self.sarsa_fits / FITS_DIR / f"fit={fit}"


#: The per-task stages, each writing ``data/<task>/<stage>/``, in pipeline order.
STAGES = tuple(name for name, value in vars(TaskDirs).items() if isinstance(value, _StageFolder))
