"""Each experiments/*/README.md asks its question again on today's params.yaml.

Every such README opens with three parts, headed ``## Question``, ``## Ask it again`` and
``## Recorded answer``, in that order. The ``dvc exp run`` commands of "Ask it again" (in fenced
code blocks, ``\\``-continued lines joined, or in inline code) set only keys of today's schema:
each ``-S key=value`` names a path of ``load_params(params.yaml).model_dump()`` (a segment may be a
task name, a key of a per-task mapping), or, written ``+key=value``, a new key of a mapping that
exists. The values of one command, read with ``yaml.safe_load`` and applied together to a copy of
params.yaml, validate with ``parse_params``; DVC's own ``-S`` (``dvc.utils.hydra.apply_overrides``)
applies them to a copy of the file with the same result; and each target is a stage of dvc.yaml
(``name@item`` for a ``foreach`` stage, with the item in its list).

Each check is a function of a README's text, tested on experiments/ and on small texts that break
it, so that a check which could never fail fails here.
"""

from __future__ import annotations

import copy
import importlib
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from ssmdp.config import ConfigError, load_params, parse_params

REPO = Path(__file__).resolve().parent.parent
EXPERIMENTS = REPO / "experiments"
PARAMS = REPO / "params.yaml"
DVC_YAML = REPO / "dvc.yaml"

#: The headed parts every experiment README opens with, in this order.
PARTS = ("Question", "Ask it again", "Recorded answer")
#: The sentence a README's "Ask it again" holds when it gives no command at all.
NOT_ASKABLE = "cannot be asked"

HEADING = re.compile(r"^##[ \t]+(.+?)[ \t]*$", re.MULTILINE)  # level 2 only: not ###
FENCE = re.compile(r"^[ \t]*```[^\n]*\n(.*?)^[ \t]*```[ \t]*$", re.MULTILINE | re.DOTALL)
INLINE = re.compile(r"`([^`\n]*\bdvc exp run\b[^`\n]*)`")
DVC_EXP_RUN = ("dvc", "exp", "run")
#: Options of ``dvc exp run`` that take a value (``-S``/``--set-param`` are read apart).
VALUE_OPTIONS = {"-n", "--name", "-m", "--message", "-j", "--jobs", "-C", "--copy-paths"}
SET_OPTIONS = {"-S", "--set-param"}
FOREACH = re.compile(r"^\$\{([A-Za-z0-9_.\-]+)\}$")


def readmes(root: Path = EXPERIMENTS) -> list[Path]:
    return sorted(p / "README.md" for p in root.iterdir() if p.is_dir() and (p / "README.md").is_file())


# --- the three parts ------------------------------------------------------------------------------


def headings(text: str) -> list[str]:
    """The level-2 headings of a markdown text, outside fenced code blocks, in order."""
    return [m[1] for m in HEADING.finditer(FENCE.sub("", text))]


def missing_parts(text: str) -> list[str]:
    """What is wrong with the text's opening parts: [] if its first three level-2 headings are
    exactly :data:`PARTS`, each with something under it."""
    found = headings(text)
    problems = [f"no heading '## {p}'" for p in PARTS if p not in found]
    if not problems and found[: len(PARTS)] != list(PARTS):
        problems.append(f"the first headings are {found[: len(PARTS)]}, not {list(PARTS)} in that order")
    problems += [f"'## {p}' is empty" for p in PARTS if p in found and not section(text, p).strip()]
    return problems


def section(text: str, title: str) -> str:
    """The text under ``## <title>`` up to the next level-2 heading ('' if there is none)."""
    body = FENCE.sub(lambda m: m[0].replace("#", "\0"), text)  # a '#' in code heads nothing
    start = re.search(rf"^##[ \t]+{re.escape(title)}[ \t]*$", body, re.MULTILINE)
    if not start:
        return ""
    end = HEADING.search(body, start.end())
    return body[start.end() : end.start() if end else len(body)].replace("\0", "#")


# --- the commands ---------------------------------------------------------------------------------


def commands(text: str) -> list[str]:
    """Every ``dvc exp run`` command in the "Ask it again" part: one per line of a fenced block
    (backslash-continued lines joined, a leading ``$`` prompt dropped), and each inline code span."""
    part = section(text, "Ask it again")
    found = []
    for block in FENCE.findall(part):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip().removeprefix("$ ").strip()
            if "dvc exp run" in line:
                found.append(line)
    found += INLINE.findall(FENCE.sub("", part))
    return found


def module_commands(text: str) -> list[list[str]]:
    """Every ``python -m ssmdp.<module> ...`` command in the fenced blocks of "Ask it again", as the
    module's argv after ``-m`` (backslash-continued lines joined)."""
    found = []
    for block in FENCE.findall(section(text, "Ask it again")):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line.strip().removeprefix("$ "))
            if words[:2] == ["python", "-m"] and len(words) > 2 and words[2].startswith("ssmdp."):
                found.append(words[2:])
    return found


def module_command_problem(argv: list[str], params: Path = PARAMS) -> str:
    """'' if the module of ``argv`` reads its arguments (``prepare``, which validates every params
    override it is given, without running anything), else what is wrong."""
    module, *args = argv
    try:
        prepare = importlib.import_module(module).prepare
    except (ImportError, AttributeError) as err:
        return f"{module}: no such module with a prepare(argv) that checks its command ({err})"
    try:
        prepare([*args, "--params", str(params)])
    except (ConfigError, SystemExit) as err:
        return f"{module}: {err}"
    return ""


@dataclass(frozen=True)
class Assignment:
    """One ``-S`` of a command: ``text`` as DVC gets it, the dotted ``key``, the ``value`` text, and
    whether it adds a new key (``+key=value``)."""

    text: str
    key: str
    value: str
    adds: bool


@dataclass(frozen=True)
class Command:
    assignments: list[Assignment]
    targets: list[str]
    problems: list[str]


def parse_command(command: str) -> Command:
    """The ``-S`` assignments and the stage targets of one ``dvc exp run`` command line."""
    try:
        tokens = shlex.split(command, comments=True)
    except ValueError as error:
        return Command([], [], [f"does not split as a shell line ({error}): {command}"])
    for i in range(len(tokens) - 2):
        if tuple(tokens[i : i + 3]) == DVC_EXP_RUN:
            tokens = tokens[i + 3 :]
            break
    else:
        return Command([], [], [f"no 'dvc exp run' in {command}"])
    sets, targets, problems = [], [], []
    it = iter(tokens)
    for token in it:
        option, eq, inline = token.partition("=")
        if token in SET_OPTIONS or (option == "--set-param" and eq):
            value = inline if eq and option == "--set-param" else next(it, None)
            if value is None:
                problems.append(f"{token} without a value")
            else:
                sets.append(value)
        elif token in VALUE_OPTIONS:
            next(it, None)
        elif token.startswith("-"):
            continue  # a flag: --single-item, -f, --temp, ...
        else:
            targets.append(token)
    assignments = []
    for text in sets:
        key, eq, value = text.partition("=")
        key = key.strip().strip("'\"")
        file, colon, dotted = key.rpartition(":")
        if colon:
            if file != "params.yaml":
                problems.append(f"{text!r} sets a key of {file}, not of params.yaml")
            key = dotted
        adds = key.startswith("+")
        if not eq or not key.lstrip("+"):
            problems.append(f"{text!r} is not key=value")
        elif key.startswith(("++", "~")):
            problems.append(f"{text!r}: only key=value and +key=value are checked")
        else:
            assignments.append(Assignment(text, key.lstrip("+"), value, adds))
    return Command(assignments, targets, problems)


# --- the checks -----------------------------------------------------------------------------------

_MISSING = object()


def lookup(tree: Any, dotted: str) -> Any:
    """The value at a dotted path of nested dicts and lists (a list's segment is an index), or
    :data:`_MISSING`. A segment is a whole dict key, so ``Hopper-v5`` is one."""
    node = tree
    for segment in dotted.split("."):
        if isinstance(node, dict) and segment in node:
            node = node[segment]
        elif isinstance(node, list) and segment.isdigit() and int(segment) < len(node):
            node = node[int(segment)]
        else:
            return _MISSING
    return node


def key_problems(assignment: Assignment, schema: dict) -> list[str]:
    """[] if the assignment's key is a path of today's schema (``schema``: ``Params.model_dump()``),
    or, for ``+key``, a new key of a mapping that is one."""
    found = lookup(schema, assignment.key)
    if not assignment.adds:
        return [] if found is not _MISSING else [f"{assignment.key}: no such key in today's params"]
    parent = assignment.key.rpartition(".")[0]
    if not isinstance(lookup(schema, parent) if parent else schema, dict):
        return [f"+{assignment.key}: {parent or '<top level>'} is not a mapping of today's params"]
    if found is not _MISSING:
        return [f"+{assignment.key}: the key exists already (set it without '+')"]
    return []


def _merged(old: Any, new: Any) -> Any:
    """``new`` set over ``old`` as DVC's ``-S`` does: a mapping merges into a mapping, anything
    else replaces."""
    if isinstance(old, dict) and isinstance(new, dict):
        return {**old, **{k: _merged(old[k], v) if k in old else v for k, v in new.items()}}
    return new


def applied(raw: dict, assignments: list[Assignment]) -> dict:
    """A deep copy of ``raw`` with every assignment's value (read by ``yaml.safe_load``) set."""
    out = copy.deepcopy(raw)
    for a in assignments:
        *path, leaf = a.key.split(".")
        node = out
        for segment in path:
            node = node[int(segment)] if isinstance(node, list) else node[segment]
        if isinstance(node, list):
            node[int(leaf)] = _merged(node[int(leaf)], yaml.safe_load(a.value))
        else:
            node[leaf] = _merged(node.get(leaf), yaml.safe_load(a.value))
    return out


def value_problems(raw: dict, assignments: list[Assignment]) -> list[str]:
    """[] if today's raw params with all of one command's values set validate."""
    try:
        for a in assignments:
            yaml.safe_load(a.value)
    except yaml.YAMLError as error:
        return [f"{a.text!r}: the value is not YAML ({error})"]
    try:
        parse_params(applied(raw, assignments))
    except (ConfigError, KeyError, IndexError, ValueError, TypeError) as error:
        return [f"{[a.text for a in assignments]}: {error}"]
    return []


def target_problems(targets: list[str], stages: dict, params: dict) -> list[str]:
    """[] if every target is a stage of ``stages`` (dvc.yaml's), ``name@item`` for a ``foreach``
    stage with ``item`` in the list its ``${...}`` names in ``params``."""
    problems = []
    for target in targets:
        name, at, item = target.partition("@")
        stage = stages.get(name)
        if stage is None:
            problems.append(f"{target}: no stage {name!r} in dvc.yaml")
            continue
        foreach = stage.get("foreach")
        if foreach is None:
            if at:
                problems.append(f"{target}: stage {name} has no items")
            continue
        m = FOREACH.match(str(foreach)) if isinstance(foreach, str) else None
        items = lookup(params, m[1]) if m else foreach
        if not at:
            example = next(iter(items or ["<item>"]))
            problems.append(f"{target}: stage {name} runs per item; name one, e.g. {name}@{example}")
        elif not isinstance(items, list | dict) or item not in items:
            problems.append(f"{target}: {item!r} is not an item of stage {name} ({items})")
    return problems


def readme_problems(text: str, schema: dict, raw: dict, stages: dict) -> list[str]:
    """Every problem of the commands in one README's "Ask it again"."""
    problems = []
    for line in commands(text):
        command = parse_command(line)
        problems += command.problems
        keys = [p for a in command.assignments for p in key_problems(a, schema)]
        problems += keys
        if not keys and not command.problems:
            values = value_problems(raw, command.assignments)
            problems += values
            params = raw if values else applied(raw, command.assignments)
            problems += target_problems(command.targets, stages, params)
    return problems


# --- experiments/ ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def schema() -> dict:
    return load_params(PARAMS).model_dump()


@pytest.fixture(scope="module")
def raw() -> dict:
    return yaml.safe_load(PARAMS.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def stages() -> dict:
    return yaml.safe_load(DVC_YAML.read_text(encoding="utf-8"))["stages"]


EXPERIMENT_READMES = readmes()


def _id(path: Path) -> str:
    return path.parent.name


def test_there_are_experiment_readmes():
    assert EXPERIMENT_READMES, "no experiments/*/README.md"


@pytest.mark.parametrize("path", EXPERIMENT_READMES, ids=_id)
def test_readme_opens_with_the_three_parts(path):
    problems = missing_parts(path.read_text(encoding="utf-8"))
    assert not problems, f"{path.relative_to(REPO)}: {problems}"


@pytest.mark.parametrize("path", EXPERIMENT_READMES, ids=_id)
def test_readme_gives_a_command_or_says_why_not(path):
    text = path.read_text(encoding="utf-8")
    part = section(text, "Ask it again")
    assert commands(text) or module_commands(text) or NOT_ASKABLE in part, (
        f"{path.relative_to(REPO)}: 'Ask it again' has no `dvc exp run` or `python -m ssmdp...` command "
        f"and does not say it {NOT_ASKABLE} by a parameter"
    )


def _module_commands() -> list[tuple[str, list[str]]]:
    return [
        (p.parent.name, c) for p in EXPERIMENT_READMES for c in module_commands(p.read_text(encoding="utf-8"))
    ]


@pytest.mark.parametrize(("folder", "argv"), _module_commands(), ids=[f for f, _ in _module_commands()])
def test_readme_module_commands_read_on_todays_params(folder, argv):
    assert not module_command_problem(argv), module_command_problem(argv)


@pytest.mark.parametrize(
    "argv, problem",
    [
        (["ssmdp.no_such_module", "--x"], "no such module"),
        (["ssmdp.io"], "no such module"),  # a module without prepare()
        (
            [
                "ssmdp.rate_gate_pilot",
                "--task",
                "Walker2d-v5",
                "--rate",
                "0.05",
                "--seeds",
                "1",
                "--out",
                "o",
                "--variant",
                "a",
                "rates.gate.nonsense=1",
            ],
            "no such key",
        ),
    ],
)
def test_a_module_command_that_does_not_read_is_found(argv, problem):
    assert problem in module_command_problem(argv)


@pytest.mark.parametrize("path", EXPERIMENT_READMES, ids=_id)
def test_readme_commands_set_keys_and_values_of_todays_params(path, schema, raw, stages):
    problems = readme_problems(path.read_text(encoding="utf-8"), schema, raw, stages)
    assert not problems, f"{path.relative_to(REPO)}:\n" + "\n".join(problems)


def _all_commands() -> list[tuple[str, str]]:
    return [(p.parent.name, c) for p in EXPERIMENT_READMES for c in commands(p.read_text(encoding="utf-8"))]


@pytest.mark.parametrize(
    ("folder", "command"), _all_commands(), ids=[f"{f}-{i}" for i, (f, _) in enumerate(_all_commands())]
)
def test_dvc_sets_each_command_as_read_here(folder, command, tmp_path):
    """DVC's own ``-S`` applied to a copy of params.yaml: it accepts every assignment, the file
    still loads, and each key holds the value ``yaml.safe_load`` reads from the README."""
    hydra = pytest.importorskip("dvc.utils.hydra")
    parsed = parse_command(command)
    assert not parsed.problems, parsed.problems
    copied = tmp_path / "params.yaml"
    shutil.copyfile(PARAMS, copied)
    hydra.apply_overrides(copied, [f"{'+' if a.adds else ''}{a.key}={a.value}" for a in parsed.assignments])
    after = load_params(copied).model_dump()
    for a in parsed.assignments:
        assert lookup(after, a.key) == _merged(lookup(after, a.key), yaml.safe_load(a.value)), (
            f"{folder}: DVC sets {a.key} to {lookup(after, a.key)!r}, the README reads {a.value!r}"
        )


# --- the checks themselves fail on what they exist to catch ---------------------------------------

GOOD = """# A run

## Question

Does it?

## Ask it again

```sh
dvc exp run -S 'gate.timesteps.Hopper-v5=500000' \\
  -S 'gate.frontier.attack_costs.Hopper-v5=[0.3, 1.0]' gate@Hopper-v5
```

Or inline: `dvc exp run --single-item -S 'sarsa.iterations=20000' sarsa@Hopper-v5`.

## Recorded answer

No, on 2026-01-01 at commit `abc1234`.

## More

`dvc exp run -S 'gate.bogus_key=1' gate@Hopper-v5` (outside "Ask it again": not read)
"""


def _readme(command: str) -> str:
    return GOOD.replace("dvc exp run --single-item -S 'sarsa.iterations=20000' sarsa@Hopper-v5", command)


def test_a_good_readme_passes(schema, raw, stages):
    assert missing_parts(GOOD) == []
    found = commands(GOOD)
    assert len(found) == 2, found
    first = parse_command(found[0])
    assert [a.key for a in first.assignments] == [
        "gate.timesteps.Hopper-v5",
        "gate.frontier.attack_costs.Hopper-v5",
    ]
    assert first.targets == ["gate@Hopper-v5"]
    assert parse_command(found[1]).targets == ["sarsa@Hopper-v5"]
    assert readme_problems(GOOD, schema, raw, stages) == []


@pytest.mark.parametrize(
    ("command", "problem"),
    [
        ("dvc exp run -S 'gate.bogus_key=1' gate@Hopper-v5", "no such key"),
        ("dvc exp run -S 'gate.timesteps.Pong-v5=1000' gate@Hopper-v5", "no such key"),
        (
            "dvc exp run -S 'gate.timesteps.Hopper-v5=1000' -S 'gate.bogus_key=1' gate@Hopper-v5",
            "no such key",
        ),
        ("dvc exp run -S '+gate.timesteps.Hopper-v5=1000' gate@Hopper-v5", "exists already"),
        ("dvc exp run -S '+gate.attack_cost.x=1' gate@Hopper-v5", "is not a mapping"),
    ],
)
def test_a_key_outside_the_schema_is_rejected(command, problem, schema, raw, stages):
    problems = readme_problems(_readme(command), schema, raw, stages)
    assert any(problem in p for p in problems), problems


def test_a_new_key_of_a_mapping_is_accepted(schema, raw, stages):
    command = (
        "dvc exp run -S '+adversary.env_kwargs.Ant-v5.healthy_z_range=[-1.0e+9, 1.0e+9]' adversary@Ant-v5"
    )
    assert readme_problems(_readme(command), schema, raw, stages) == []


@pytest.mark.parametrize(
    "command",
    [
        "dvc exp run -S 'gate.init_attack_prob=1.5' gate@Hopper-v5",  # out of range
        "dvc exp run -S 'gate.timesteps.Hopper-v5=1e6' gate@Hopper-v5",  # YAML reads a string
        # YAML 1.1 reads an exponent without its sign as a string, where DVC reads a number
        "dvc exp run -S '+adversary.env_kwargs.Ant-v5.healthy_z_range=[-1.0e9, 1.0e9]' adversary@Ant-v5",
        "dvc exp run -S 'seeds.evaluation=700000' evaluate@Hopper-v5",  # on seeds.confirmation
        "dvc exp run -S gate.frontier.train_seeds=[1, 2] frontier@Hopper-v5",  # unquoted: split
    ],
)
def test_a_value_that_does_not_validate_is_rejected(command, schema, raw, stages):
    assert readme_problems(_readme(command), schema, raw, stages), command


@pytest.mark.parametrize(
    "command",
    [
        "dvc exp run -S 'gate.attack_cost=1.0' gat@Hopper-v5",
        "dvc exp run -S 'gate.attack_cost=1.0' gate@Pong-v5",
        "dvc exp run -S 'gate.attack_cost=1.0' gate",
        "dvc exp run -S 'gate.frontier.tasks=[Hopper-v5]' frontier@Ant-v5",  # an item it removes
    ],
)
def test_a_target_that_is_no_stage_is_rejected(command, schema, raw, stages):
    problems = readme_problems(_readme(command), schema, raw, stages)
    assert any("stage" in p for p in problems), problems


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (GOOD.replace("## Ask it again", "## How to ask"), "no heading '## Ask it again'"),
        (GOOD.replace("## Question\n\nDoes it?\n\n", "") + "\n## Question\n\nDoes it?\n", "in that order"),
        (
            GOOD.replace("## Question\n\nDoes it?\n", "## Run\n\nx\n\n## Question\n\nDoes it?\n"),
            "in that order",
        ),
        (GOOD.replace("No, on 2026-01-01 at commit `abc1234`.", ""), "'## Recorded answer' is empty"),
        (GOOD.replace("## Question", "### Question"), "no heading '## Question'"),
    ],
)
def test_missing_or_misplaced_parts_are_found(text, problem):
    assert any(problem in p for p in missing_parts(text)), missing_parts(text)


def test_a_hash_inside_a_code_block_heads_nothing():
    text = GOOD.replace("```sh\n", "```sh\n## not a heading\n", 1)
    assert missing_parts(text) == []
    assert len(commands(text)) == 2
