"""A value of the wrong type is a ConfigError naming the setting, the value and the type, for
every setting of the config tree and every argument of `learn` and `make_config`, before any
work; a value of the right type is taken as plain Python (2.5 is never truncated to 2)."""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.experiment import api
from multires_q.settings import schema, validation
from multires_q.testing import plants as toys

PLANT = toys.UNIT_SQUARE
BASE = dict(goal=1.0, band=0.1)
UNTYPED = {"panel.n_panels"}  # `Any`: an int, a pair or null, checked by `panel_counts`


def wrong_value(kind):
    """A value that is not a `kind`, derived from the annotation alone (None: no such value)."""
    if kind is typing.Any:
        return None
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return wrong_value(next(m for m in typing.get_args(kind) if m is not type(None)))
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (list, Sequence):
        return [wrong_value(args[0])]
    if origin in (dict, Mapping):
        return ["not", "a", "mapping"]
    if dataclasses.is_dataclass(kind):
        return 1
    return {bool: "yes", int: 2.5, float: "high", str: 2.5}.get(kind, 2.5)


def settings(cls=schema.Config, prefix=""):
    """(dotted name, declared type) of every setting in the config tree, groups included."""
    for name, kind in validation.setting_types(cls).items():
        yield f"{prefix}{name}", kind
        if dataclasses.is_dataclass(kind):
            yield from settings(kind, f"{prefix}{name}.")


SETTINGS = [(name, kind) for name, kind in settings() if name not in UNTYPED]


def test_the_table_covers_every_setting_of_the_tree():
    names = [name for name, _ in settings()]
    assert len(names) > 150 and "agent.gamma" in names and "dqn.tuning.hidden" in names
    assert {name for name, kind in settings() if wrong_value(kind) is None} == UNTYPED


@pytest.mark.parametrize(("name", "kind"), SETTINGS, ids=[n for n, _ in SETTINGS])
def test_a_wrong_typed_override_names_the_setting_and_the_value(name, kind):
    value = wrong_value(kind)
    with pytest.raises(ConfigError) as info:
        api.make_config(PLANT, **BASE, overrides={name: value})
    message = str(info.value)
    assert message.startswith(f"{name} must be ") and repr(value)[:8] in message, message
    assert "\n" not in message


@pytest.mark.parametrize(("name", "kind"), SETTINGS, ids=[n for n, _ in SETTINGS])
def test_a_wrong_typed_setting_fails_validation_naming_it(name, kind):
    cfg = schema.Config()
    *parents, leaf = name.split(".")
    node = cfg
    for part in parents:
        node = getattr(node, part)
    setattr(node, leaf, wrong_value(kind))
    with pytest.raises(ConfigError, match=rf"^{name} must be "):
        validation.validate(cfg)


def _arguments(fn):
    hints = typing.get_type_hints(fn)
    return [(name, hints[name]) for name, p in inspect.signature(fn).parameters.items()
            if name != "plant" and p.kind != p.VAR_KEYWORD]


ARGUMENTS = [(fn, name, kind) for fn in (api.make_config, api.learn)
             for name, kind in _arguments(fn)]


@pytest.mark.parametrize(("fn", "name", "kind"), ARGUMENTS,
                         ids=[f"{fn.__name__}-{name}" for fn, name, _ in ARGUMENTS])
def test_a_wrong_typed_argument_names_itself_before_any_work(fn, name, kind, tmp_path):
    args = dict(BASE, **{name: wrong_value(kind)})
    if fn is api.learn:
        args.setdefault("run_dir", tmp_path / "run")
    with pytest.raises(ConfigError, match=rf"^learn: {name} must be "):
        fn(PLANT, **args)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"M": 2.5}, "learn: M must be an integer, got 2.5 (float)"),
    ({"M": True}, "learn: M must be an integer, got True (bool)"),
    ({"seeds": 2.5}, "learn: seeds must be an integer or a list of integers, got 2.5 (float)"),
    ({"figures": "no"}, "learn: figures must be true or false, got 'no' (str)"),
    ({"goal": "high"}, "learn: goal must be a number, got 'high' (str)"),
    ({"lower": [0, "a"]}, "learn: lower must be a list of numbers or null, got [0, 'a'] (list)"),
    ({"overrides": {"agent.gamma": "high"}}, "agent.gamma must be a number, got 'high' (str)"),
    ({"overrides": {"agent": 1}}, "agent must be a group of settings (AgentConfig), got 1 "
                                  "(int); set its settings by their dotted names, such as "
                                  "agent.episodes_per_level"),
    ({"overrides": {"discretization.M": 2.5}}, "discretization.M must be an integer, got 2.5"),
    ({"overrides": {"panel.fit": "false"}}, "panel.fit must be true or false, got 'false'"),
    ({"overrides": {"airfoil.axes": "x"}}, "airfoil.axes must be a list of strings, got 'x'"),
])
def test_the_findings_type_mistakes_are_config_errors(kwargs, message):
    with pytest.raises(ConfigError) as info:
        api.make_config(PLANT, **dict(BASE, **kwargs))
    assert str(info.value).startswith(message)


def test_values_of_the_right_type_are_taken_as_plain_python():
    cfg = api.make_config(PLANT, goal=1, band=0.1, M=np.int64(2), seeds=np.int64(2),
                          lower=np.array([0.0, 0.0]), h=(0.25, 0.25), overrides={
                              "agent.episodes_per_level": np.int64(400), "agent.gamma": 1 - 0.1,
                              "agent.eps_end": 0, "evaluation.optimum_h": (0.125, 0.125)})
    assert (cfg.discretization.M, cfg.num_seeds, cfg.agent.episodes_per_level) == (2, 2, 400)
    assert type(cfg.agent.episodes_per_level) is int and type(cfg.agent.eps_end) is float
    assert cfg.evaluation.optimum_h == [0.125, 0.125] and cfg.goal.value == 1.0
    assert cfg.airfoil.lower == [0.0, 0.0] and type(cfg.airfoil.lower[0]) is float
