"""Every Hydra config composes against the typed schema; bad values fail eagerly and clearly."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

from multires_q.core.errors import ConfigError
from multires_q.settings import adapter, schema, validation

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
schema.register_configs()


def _compose(overrides=(), hydra=False):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra)


def _group_options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIGS / group).glob("*.yaml"))


def test_default_config_is_the_papers_numerical_example():
    cfg = validation.from_dictconfig(_compose())
    assert cfg.discretization.h == [0.5, 0.5] and cfg.discretization.g_f == 0.2
    assert cfg.discretization.M == 3 and cfg.goal.value == 0.2 and cfg.goal.band == 0.05
    assert cfg.agent.episodes_per_level == 5000 and cfg.agent.record_every == 200
    assert cfg.airfoil.lower == [10.0, 0.0] and cfg.airfoil.upper == [18.0, 5.0]
    assert adapter.level_bands(cfg) == pytest.approx([0.05, 0.01, 0.002])
    assert adapter.baseline_episodes(cfg) == 15000


@pytest.mark.parametrize("group", ["experiment", "launcher"])
def test_every_group_option_composes(group):
    for option in _group_options(group):
        cfg = _compose([f"{group}={option}"])
        validation.from_dictconfig(cfg)


def test_sweep_file_composes_into_a_multirun_over_g_f_and_M():
    cfg = _compose(["+sweep=gf_M"], hydra=True)
    assert cfg.hydra.mode.name == "MULTIRUN"
    params = cfg.hydra.sweeper.params
    assert params["discretization.g_f"] == "0.1,0.2,0.25,0.5"
    assert params["discretization.M"] == "2,3,4"


@pytest.mark.parametrize(("override", "setting", "value"), [
    ("discretization.g_f=0.25", "discretization.g_f", 0.25),
    ("discretization.M=4", "discretization.M", 4), ("goal.value=0.3", "goal.value", 0.3),
    ("goal.band=0.1", "goal.band", 0.1),
    ("agent.episodes_per_level=1000", "agent.episodes_per_level", 1000), ("seed=3", "seed", 3),
    ("num_seeds=2", "num_seeds", 2), ("num_envs=64", "num_envs", 64),
    ("num_envs=16384", "num_envs", 16384),  # above record_every: the streaming regime
    ("discretization.h=[1.0,0.5]", "discretization.h", [1.0, 0.5]),
    ("experiment=smoke", "name", "smoke")])
def test_documented_override_names_exist_and_take_effect(override, setting, value):
    cfg, default = (validation.from_dictconfig(_compose(o)) for o in ([override], []))
    for part in setting.split("."):
        cfg, default = getattr(cfg, part), getattr(default, part)
    assert cfg == value != default


@pytest.mark.parametrize("override", ["agent.episodes=10", "discretization.gf=0.2", "nmu_seeds=3"])
def test_a_misspelt_key_fails_at_composition(override):
    with pytest.raises((ConfigCompositionException, ConfigAttributeError, ConfigKeyError)):
        _compose([override])


@pytest.mark.parametrize("override", ["num_seeds=abc", "discretization.M=two",
                                      "agent.learning_rate=fast"])
def test_a_wrong_type_fails_at_composition(override):
    with pytest.raises((ConfigCompositionException, ValidationError)):
        _compose([override])


BAD_VALUES = [
    ("discretization.g_f=0.0", "discretization.g_f"),
    ("discretization.g_f=1.0", "discretization.g_f"),
    ("discretization.g_f=-0.5", "discretization.g_f"),
    ("discretization.M=0", "discretization.M"),
    ("discretization.h=[0.5,-0.5]", "discretization.h"),
    ("discretization.h=[0.5]", "discretization.h"),
    ("discretization.bands=[0.05,0.01]", "discretization.bands"),
    ("discretization.rule=blob", "discretization.rule"),
    ("airfoil.lower=[18.0,0.0]", "airfoil.lower/upper"),
    ("airfoil.upper=[9.0,5.0]", "airfoil.lower/upper"),
    ("airfoil.axes=[thickness,span]", "airfoil.axes"),
    ("agent.episodes_per_level=0", "agent.episodes_per_level"),
    ("agent.episodes_per_level=-5", "agent.episodes_per_level"),
    ("agent.episodes_per_level=300", "agent.episodes_per_level"),
    ("agent.learning_rate=0", "agent.learning_rate"),
    ("agent.gamma=1.5", "agent.gamma"),
    ("agent.q_init=-0.001", "agent.q_init"),
    ("agent.q_init=nan", "agent.q_init"),
    ("num_seeds=0", "num_seeds"),
    ("num_envs=0", "num_envs"),
    ("num_envs=-1", "num_envs"),
    ("seed=-1", "seed"),
    ("evaluation.runs=0", "evaluation.runs"),
    ("goal.band=0", "goal.band"),
    ("panel.n_panels=0", "panel.n_panels"),
]


@pytest.mark.parametrize(("override", "setting"), BAD_VALUES)
def test_bad_values_raise_a_config_error_naming_the_setting(override, setting):
    value = override.split("=", 1)[1]
    with pytest.raises(ConfigError) as info:
        validation.from_dictconfig(_compose([override]))
    message = str(info.value)
    assert setting in message
    assert "\n" not in message
    assert value.strip("[]").split(",")[0] in message or "needs" in message


def test_every_config_group_is_a_choice_and_every_file_sets_something():
    """Defaults come from the dataclasses (the structured config); a group exists to choose
    between files that each set something (`sweep/` adds one with +sweep=)."""
    for group in sorted(p for p in CONFIGS.iterdir() if p.is_dir()):
        options = _group_options(group.name)
        assert len(options) >= 2 or group.name == "sweep", group
        for option in options:
            text = (group / f"{option}.yaml").read_text()
            assert any(line.strip() and not line.lstrip().startswith("#")
                       for line in text.splitlines()), f"{group.name}/{option}.yaml"


def test_the_composed_default_is_the_schemas_default():
    assert validation.from_dictconfig(_compose()) == schema.Config()


def test_jax_info_noise_is_kept_out_of_the_run_log_but_its_warnings_are_not():
    logging = _compose(hydra=True).hydra.job_logging
    assert logging.loggers.jax.level == "WARNING"  # "Unable to initialize backend 'tpu'" is INFO
    assert logging.root.level == "INFO"


def test_an_unknown_learner_stops_with_one_line_naming_the_setting_and_the_value(tmp_path,
                                                                                 capsys):
    from multires_q.experiment import cli

    assert set(cli.PIPELINES) == {"hierarchy", "single_resolution", "dqn", "ppo"}
    with pytest.raises(SystemExit) as stop:
        cli.run_from_dictconfig(_compose(["learner=sac"]), tmp_path / "run")
    assert stop.value.code == 2
    assert capsys.readouterr().err == ("multires_q: error: learner must be one of ('hierarchy', "
                                       "'single_resolution', 'dqn', 'ppo'), got 'sac'\n")
    assert not (tmp_path / "run").exists()  # before any work
