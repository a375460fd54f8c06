"""The README works as written: its code examples run, and every command in it is valid."""

from __future__ import annotations

import functools
import itertools
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multires_q.experiment import cli
from multires_q.settings import schema, validation

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
schema.register_configs()


def _section_blocks(title: str) -> list[str]:
    text = README.read_text()
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return re.findall(r"```python\n(.*?)```", text[start:end if end >= 0 else None], flags=re.S)


def _cheap_lift(points):
    """A linear stand-in for the panel method's c_l (t % and m % in the first two columns)."""
    points = np.asarray(points)
    return 0.115 * points[:, 1] + 0.002 * (points[:, 0] - 14.0)


def test_the_environment_section_has_a_gymnax_and_a_gymnasium_example():
    blocks = _section_blocks("Use the environment from your own code")
    assert len(blocks) == 2
    assert "envs.make(" in blocks[0] and "gymnasium.make(" in blocks[1]
    assert all(len(b.strip().splitlines()) <= 12 for b in blocks)  # "a ten-line example"


@pytest.mark.parametrize("which", [0, 1], ids=["gymnax", "gymnasium"])
def test_the_environment_examples_run(which, monkeypatch, tmp_path, capsys):
    from multires_q.plants.panel import PanelPlant

    # A cheap stand-in for the panel table (the examples would otherwise solve up to 100,651
    # airfoils into ./.cache/panel on a fresh clone); everything else runs as written.
    monkeypatch.setattr(PanelPlant, "lift", lambda self, full, direct=False: _cheap_lift(
        full[:, :2]))
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(_section_blocks("Use the environment from your own code")[which],
                 f"README block {which}", "exec"), ns)
    out = capsys.readouterr().out
    if which == 0:  # gymnax: 20 random steps, then the last step's outcome
        env, params, obs, state = ns["env"], ns["params"], ns["obs"], ns["state"]
        assert out == (f"{int(obs)} {float(ns['reward'])} {bool(ns['terminated'])} "
                       f"{bool(ns['truncated'])} {bool(ns['info']['success'])}\n")
        assert int(obs) == int(state.vertex) and 0 <= int(obs) < env.observation_space(params).n
        assert 0 <= int(state.time) <= params.max_steps_in_episode
    else:  # Gymnasium: the camber walk, whose steps (0.115 x 0.02 = 0.0023 in c_l) cannot jump
        # the final band (2 x 0.002 wide), ends in it: terminated by success, not truncated.
        obs, info, frame = ns["obs"], ns["info"], ns["frame"]
        assert out == f"{obs} {ns['terminated']} {ns['truncated']} {info} {frame.shape}\n"
        assert ns["terminated"] is True and ns["truncated"] is False
        assert info == {"left_domain": False, "success": True}
        assert abs(float(obs[-1])) <= ns["env"].unwrapped.params.goal_band  # c_l - g
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def _run_library_block() -> dict:
    (block,) = _section_blocks("Use the library from your own code")
    namespace: dict = {}
    exec(compile(block, "README library block", "exec"), namespace)
    return namespace


def test_the_bring_your_own_system_example_learns_its_toy_plant(capsys, tmp_path,
                                                                 monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # learn()'s run directory
    monkeypatch.delenv("MULTIRES_Q_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # its caches: not the home
    (block,) = _section_blocks("Bring your own system")
    assert len(block.strip().splitlines()) <= 20
    ns = {}
    exec(compile(block, "README block", "exec"), ns)
    result = ns["result"]
    assert result.success >= 0.97 and result.optimal_policy_success >= 0.97
    assert result.success <= result.max_success and result.converged == (True, True)
    assert [lv.n_states for lv in result.levels] == [1331, 1331]
    assert (result.run_dir / "summary.json").is_file()
    assert capsys.readouterr().out.startswith(f"success {result.success:.3f} (Q* ")


def test_the_library_example_runs(monkeypatch, capsys):
    from multires_q.aero import panel

    monkeypatch.setattr(panel, "lift_table", _cheap_lift)  # the panel method is below
    levels = _run_library_block()["levels"]
    assert len(levels) == 3 and capsys.readouterr().out.count("\n") == 2


@pytest.mark.slow
def test_the_library_example_prints_the_papers_level_sizes(capsys):
    from multires_q.discretization.hierarchy import hierarchy_counts

    levels = _run_library_block()["levels"]  # the real panel method: about 1,200 solves
    assert [lv.states.n_states for lv in levels] == [187, 891, 8421]
    assert tuple(hierarchy_counts(levels)) == (9043, 36172)
    assert "[187, 891, 8421]" in capsys.readouterr().out


# ---- every command of the README's ```bash blocks ---------------------------------------------
# make targets must exist; run.py overrides compose from configs/ and pass the schema's
# validation (every job of a multirun, sweep files included); benchmark.py names must be ones
# the script accepts. A command of any other kind fails, so that it gets a check here.

PYTHONS = {"python", "python3", ".venv/bin/python"}
SHELL_OPERATORS = re.compile(r"[<>|;&`]")


def bash_commands(text: str) -> list[list[str]]:
    """The commands of text's ```bash blocks as word lists (continuations joined, comments off)."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in re.sub(r"\\\n\s*", " ", block).splitlines():
            words = shlex.split(line, comments=True)
            while words and re.match(r"^[A-Z_][A-Z0-9_]*=", words[0]):  # VAR=value python ...
                words = words[1:]
            if words:
                commands.append(words)
    return commands


@functools.cache
def make_targets() -> frozenset[str]:
    """The targets the Makefile defines."""
    text = (ROOT / "Makefile").read_text()
    return frozenset(re.findall(r"^([A-Za-z0-9_-]+)\s*:(?!=)", text, flags=re.M))


@functools.cache
def benchmark_names() -> frozenset[str]:
    """The benchmark names `python experiments/benchmark.py NAME` accepts (from its --help)."""
    out = subprocess.run([sys.executable, str(ROOT / "experiments" / "benchmark.py"), "--help"],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return frozenset(re.search(r"\{([\w,-]+)\}", out).group(1).split(","))


def _expanded(overrides) -> list[tuple[str, ...]]:
    """One override list per job: each sweep override (a,b,c) expanded, the product taken."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    choices = []
    for o in OverridesParser.create().parse_overrides(list(overrides)):
        if o.is_sweep_override():
            choices.append([f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()])
        else:
            choices.append([o.input_line])
    return list(itertools.product(*choices))


@functools.cache
def _job_error(job: tuple[str, ...]) -> str | None:
    """Why one job's overrides do not give a valid config (None when they do)."""
    from hydra import compose
    from omegaconf import open_dict

    try:
        cfg = compose(config_name="config", overrides=list(job), return_hydra_config=True)
        swept = {k: v for k, v in (cfg.hydra.sweeper.get("params") or {}).items()
                 if not any(o.lstrip("+~").split("=", 1)[0] == k for o in job)}
        if swept:  # a sweep file (+sweep=...): every job of its hydra.sweeper.params
            sweep_jobs = _expanded([f"{k}={v}" for k, v in swept.items()])
            return next(filter(None, (_job_error(job + extra) for extra in sweep_jobs)), None)
        with open_dict(cfg):
            del cfg["hydra"]  # what the job itself sees
        cli.pipeline(validation.from_dictconfig(cfg).learner)
    except Exception as err:  # composition, schema and validation errors alike
        return f"{type(err).__name__}: {err}".splitlines()[0]
    return None


def _run_errors(args: list[str]) -> list[str]:
    flags = [a for a in args if a.startswith("-")]
    overrides = [a for a in args if not a.startswith("-")]
    errors = [f"unknown flag {f}" for f in flags if f not in ("-m", "--multirun")]
    try:
        jobs = _expanded(overrides)
    except Exception as err:
        return errors + [f"{type(err).__name__}: {err}".splitlines()[0]]
    return errors + sorted({e for e in map(_job_error, jobs) if e})


def _benchmark_errors(args: list[str]) -> list[str]:
    if not args or args[0] not in benchmark_names():
        return [f"benchmark name {args[:1]} is not one of {sorted(benchmark_names())}"]
    return _run_errors([a for a in args[1:] if "=" in a and not a.startswith("-")])


def _make_errors(args: list[str]) -> list[str]:
    variables = dict(a.split("=", 1) for a in args if "=" in a)
    targets = [a for a in args if "=" not in a]
    errors = [f"make target {t!r} is not in the Makefile" for t in targets
              if t not in make_targets()]
    errors += [f"{p} does not exist" for p in variables.get("NOTEBOOKS", "").split()
               if not (ROOT / p).is_file()]
    if "run" in targets:
        errors += _run_errors(shlex.split(variables.get("ARGS", "")))
    if "bench" in targets:
        errors += _benchmark_errors(shlex.split(variables.get("ARGS", "")))
    return errors


def tracked_stores(commands: list[list[str]]) -> frozenset[str]:
    """The MLflow stores the commands' `tracker=mlflow` runs write, as checkout-relative URIs.

    A single run's is outputs/mlflow.db; a multirun's is in its `hydra.sweep.dir` (one without
    a fixed directory writes into a dated one, which no README command can name).
    """
    from multires_q.reporting import tracker

    stores = set()
    for words in commands:
        if words[0] not in PYTHONS or words[1:2] != ["experiments/run.py"]:
            continue
        if "tracker=mlflow" not in words:
            continue
        sweep_dirs = [w.split("=", 1)[1] for w in words if w.startswith("hydra.sweep.dir=")]
        multirun = "-m" in words or any(w.startswith("+sweep=") for w in words)
        if multirun and not sweep_dirs:
            continue
        root = ROOT / (sweep_dirs[-1] if multirun else "outputs")
        uri, _ = tracker.store_location(schema.TrackerConfig(kind="mlflow"), root=root)
        stores.add("sqlite:///" + str(Path(uri.removeprefix("sqlite:///")).relative_to(ROOT)))
    return frozenset(stores)


def _mlflow_errors(args: list[str], stores: frozenset[str]) -> list[str]:
    if args[:1] != ["ui"] or "--backend-store-uri" not in args[:-1]:
        return ["an mlflow command other than `mlflow ui --backend-store-uri URI`"]
    uri = args[args.index("--backend-store-uri") + 1]
    return [] if uri in stores else [f"no tracker=mlflow command writes {uri} (they write "
                                     f"{sorted(stores)})"]


def command_errors(words: list[str], stores: frozenset[str] = frozenset()) -> list[str]:
    """What is wrong with one README command (an empty list: nothing); `stores`: the MLflow
    stores that the README's tracked runs write."""
    if any(SHELL_OPERATORS.search(w) for w in words):
        return ["a placeholder or shell operator (<, >, |, ;, &) in the command"]
    if words[0] == "make":
        return _make_errors(words[1:])
    if words[0] == "mlflow":
        return _mlflow_errors(words[1:], stores)
    if words[0] in PYTHONS and len(words) > 1:
        if not (ROOT / words[1]).is_file():
            return [f"{words[1]} does not exist"]
        if words[1] == "experiments/run.py":
            return _run_errors(words[2:])
        if words[1] == "experiments/benchmark.py":
            return _benchmark_errors(words[2:])
        if words[1] in ("experiments/aggregate.py", "experiments/notebooks.py"):
            return []
    return ["not a kind of command this test checks: add a check for it"]


def readme_errors(text: str) -> dict[str, list[str]]:
    """command -> its errors, for every command of text's ```bash blocks that has any."""
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        commands = bash_commands(text)
        stores = tracked_stores(commands)
        found = {shlex.join(words): command_errors(words, stores) for words in commands}
    return {command: errors for command, errors in found.items() if errors}


def test_the_readme_has_the_commands_it_promises():
    commands = {" ".join(w[:3]) for w in bash_commands(README.read_text())}
    for expected in ("make run", "make test", "make lab", "make notebooks",
                     "python experiments/run.py experiment=three_dof",
                     "python experiments/run.py experiment=four_dof",
                     "python experiments/run.py experiment=paper_sequence",
                     "python experiments/run.py experiment=paper_dqn",
                     "python experiments/run.py +sweep=gf_M",
                     "mlflow ui --backend-store-uri"):
        assert expected in commands


def test_every_readme_command_is_valid():
    assert readme_errors(README.read_text()) == {}


@pytest.mark.parametrize(("before", "after"), [
    ("run.py experiment=three_dof", "run.py experiment=three_dof discretization.gff=0.2"),
    ("run.py experiment=four_dof", "run.py experiment=five_dof"),
    ("discretization.g_f=0.2,0.25", "discretization.g_f=0.2,1.25"),  # one job of the multirun
    ("run.py +sweep=gf_M ", "run.py +sweep=gf_M agent.gamma=2 "),
    ("make lint", "make lints"),
    ("benchmark.py learners", "benchmark.py learner"),
    ("sqlite:///multirun/gf_M/mlflow.db", "sqlite:///multirun/gf_m/mlflow.db"),
], ids=["misspelt-key", "missing-experiment", "bad-sweep-value", "bad-value-beside-a-sweep-file",
        "missing-make-target", "unknown-benchmark", "mlflow-store-no-run-writes"])
def test_the_command_check_fails_on_a_broken_command(before, after):
    text = README.read_text()
    assert before in text
    broken = readme_errors(text.replace(before, after, 1))
    assert len(broken) == 1 and after.split()[-1] in next(iter(broken))
