"""The plant interface: a toy plant's goal set by hand, the three built-in plants through one
hierarchy, the checked and cached tables, `learn`'s arguments, and the minimum-drag experiment
at a tiny size against its brute force."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.plants.base import PlantError, PlantTable
from multires_q.plants.function import FunctionPlant
from multires_q.settings import adapter, schema, validation
from multires_q.settings.plant_table import goal_table, make_plant
from multires_q.testing import plants as toys

ROOT = Path(__file__).resolve().parents[1]


def _plane_config() -> schema.Config:
    cfg = schema.Config()
    cfg.plant.kind, cfg.plant.target = "function", "multires_q.testing.plants.plane"
    cfg.plant.outputs = ["s"]
    cfg.airfoil.axes, cfg.airfoil.lower, cfg.airfoil.upper = ["x", "y"], [0.0, 0.0], [1.0, 1.0]
    d = cfg.discretization
    d.h, d.g_f, d.M = [0.25, 0.25], 0.5, 2
    cfg.goal.value, cfg.goal.band, cfg.goal.output = 1.0, 0.05, "s"
    cfg.progress = False
    validation.validate(cfg)
    return cfg


def test_a_toy_plant_s_pseudo_goals_are_its_closed_form_goal_set():
    # x + y = 1 on [0, 1]^2: on the 0.25 lattice exactly the five diagonal vertices lie within
    # 0.05 of the goal (the next ones are 0.25 away); on the 0.125 lattice the nine, within
    # 0.025. Level 2's box is the whole square (the pseudo-goals span it).
    from multires_q.reporting import outputs

    levels = adapter.build_levels(_plane_config())
    assert outputs.axis_labels(_plane_config()) == ("x", "y")  # figures label any plant's axes
    goals = [sorted(map(tuple, np.round(lv.coords()[lv.pseudo_goals], 12).tolist()))
             for lv in levels]
    assert goals[0] == [(0.0, 1.0), (0.25, 0.75), (0.5, 0.5), (0.75, 0.25), (1.0, 0.0)]
    assert goals[1] == [(k / 8, 1 - k / 8) for k in range(9)]
    assert [lv.n_states for lv in levels] == [25, 81]
    assert [lv.goal_band for lv in levels] == [0.05, 0.025]
    np.testing.assert_array_equal(levels[1].cl, levels[1].coords().sum(axis=1))


def test_the_three_built_in_plants_go_through_the_same_hierarchy(panel_cache):
    # Each level's goal output is the plant's own value at its states, whatever the plant.
    cases = {"panel": {}, "neuralfoil": {}, "function": {"target": "multires_q.testing.plants"
                                                                   ".lift_like",
                                                         "outputs": ["c_l"]}}
    for kind, extra in cases.items():
        cfg = schema.Config()
        cfg.plant.kind = kind
        for k, v in extra.items():
            setattr(cfg.plant, k, v)
        cfg.panel.cache_dir, cfg.progress = panel_cache, False
        cfg.discretization.h, cfg.discretization.g_f, cfg.discretization.M = [2.0, 1.0], 0.5, 2
        cfg.goal.band = 0.1
        validation.validate(cfg)
        lift = goal_table(cfg)
        levels = adapter.build_levels(cfg, lift)
        plant = make_plant(cfg)
        assert lift.table.plant.name == plant.name
        for lv in levels:
            full = lift.table.plant_points(lv.coords())
            np.testing.assert_allclose(lv.cl, plant.evaluate_outputs(full, ["c_l"])[:, 0],
                                       rtol=0, atol=1e-12, err_msg=kind)
            assert lv.pseudo_goals.any()


def test_a_plant_table_checks_caches_and_fixes_the_axes_outside_the_state(tmp_path, caplog):
    calls = []

    def cube(points):
        calls.append(len(points))
        return np.stack([points.sum(axis=1), points.prod(axis=1)], axis=1)

    plant = FunctionPlant(cube, [("a", 0, 1), ("b", 0, 1), ("c", 0, 2)], ["sum", "prod"],
                          identity="cube-v1")
    table = PlantTable(plant, ["c", "a"], {"b": 0.5}, cache_dir=str(tmp_path))
    pts = np.array([[2.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(table.plant_points(pts), [[0.0, 0.5, 2.0], [1.0, 0.5, 1.0]])
    with caplog.at_level(logging.INFO, logger="multires_q"):
        first = table(pts, ["prod", "sum"])
        again = table(pts, ["prod", "sum"])
    np.testing.assert_array_equal(first, [[0.0, 2.5], [0.5, 2.5]])
    np.testing.assert_array_equal(again, first)
    assert calls == [2] and "from the cache" in caplog.text
    assert table.output("sum")(pts).tolist() == [2.5, 2.5]
    with pytest.raises(ConfigError, match=r"output=.nope.: plant 'cube' has no output 'nope'"):
        table.output("nope")
    with pytest.raises(ConfigError, match=r"axes \['b'\] are neither state axes"):
        PlantTable(plant, ["c", "a"])
    with pytest.raises(ConfigError, match=r"axis 'c' spans \[0, 3\], outside the bounds plant "
                                         r"'cube'"):
        table.check_box([0, 0], [3, 1])
    bad = FunctionPlant(lambda p: np.full(len(p), np.inf), [("a", 0, 1)], ["y"], name="inf")
    with pytest.raises(PlantError, match=r"plant 'inf' returned inf for output 'y' at "
                                         r"\{'a': 0.25\} \(2 non-finite values in 2 points\)"):
        PlantTable(bad, ["a"])(np.array([[0.25], [0.5]]), ["y"])


SCALE = 1.0  # a global the function below reads


def _scaled_sum(points):
    return SCALE * points.sum(axis=1)


def _plain_sum(points):
    return points.sum(axis=1)


HELPER = _plain_sum  # a helper the function below calls


def _through_a_helper(points):
    return HELPER(points)


def _changed_function(case: str, tmp_path: Path, monkeypatch):
    """(make, change): `make()` builds the function as a run would (its max over the unit
    square 2.0); `change()` makes it 4.0 while every source text stays the same."""
    if case == "global":
        return (lambda: _scaled_sum), lambda: monkeypatch.setitem(globals(), "SCALE", 2.0)
    if case == "helper":
        return (lambda: _through_a_helper), lambda: monkeypatch.setitem(
            globals(), "HELPER", lambda p: 2.0 * p.sum(axis=1))
    if case == "closure":
        setting = {"k": 1.0}

        def make():
            k = setting["k"]
            return lambda p: k * (p[:, 0] + p[:, 1])  # one source text for every k

        return make, lambda: setting.update(k=2.0)
    data = tmp_path / "scale.txt"  # "file"
    data.write_text("1.0\n")

    def from_file(points):
        return float(data.read_text()) * points.sum(axis=1)

    return (lambda: from_file), lambda: data.write_text("2.0\n")


@pytest.mark.parametrize("case", ["global", "closure", "helper", "file"])
def test_a_function_plant_without_an_identity_is_never_served_an_old_table(
        case, tmp_path, monkeypatch):
    # Each run builds its plant again; without an identity nothing is kept on disk, so the
    # second run's table holds the function's new values, not the first run's.
    make, change = _changed_function(case, tmp_path, monkeypatch)
    cache = tmp_path / "cache"
    pts = np.stack(np.meshgrid(np.linspace(0, 1, 3), np.linspace(0, 1, 3)), -1).reshape(-1, 2)

    def run():
        plant = FunctionPlant(make(), [("x", 0, 1), ("y", 0, 1)], ["y"])
        return PlantTable(plant, ["x", "y"], cache_dir=str(cache))(pts, ["y"]).max()

    assert run() == 2.0
    change()
    assert run() == 4.0
    assert not cache.exists()


def test_a_function_plant_is_cached_under_the_identity_its_author_gives(tmp_path, monkeypatch):
    calls = []

    def scaled(points):
        calls.append(len(points))
        return SCALE * points.sum(axis=1)

    pts = np.array([[1.0, 1.0], [0.0, 0.5]])

    def table(identity):
        plant = FunctionPlant(scaled, [("x", 0, 1), ("y", 0, 1)], ["y"], identity=identity)
        return PlantTable(plant, ["x", "y"], cache_dir=str(tmp_path))(pts, ["y"]).max()

    assert table("v1") == 2.0 and table("v1") == 2.0 and calls == [2]  # the second from disk
    monkeypatch.setitem(globals(), "SCALE", 2.0)
    assert table("v2") == 4.0 and calls == [2, 2]  # a new version string: a new table
    with pytest.raises(ConfigError, match="identity= must be a non-empty version string"):
        FunctionPlant(scaled, [("x", 0, 1)], ["y"], identity=True)


def test_learn_checks_its_arguments_before_any_table():
    import multires_q

    plant = toys.UNIT_SQUARE
    with pytest.raises(ConfigError, match="band= .* or bands= .*not both"):
        multires_q.learn(plant, goal=1.0, band=0.1, bands=[0.1, 0.02])
    with pytest.raises(ConfigError, match=r"axes \['z'\] are not axes of plant 'unit_square'"):
        multires_q.learn(plant, goal=1.0, band=0.1, axes=["x", "z"])
    with pytest.raises(ConfigError, match="unknown setting 'agent.gama'"):
        multires_q.learn(plant, goal=1.0, band=0.1, **{"agent.gama": 0.9})
    with pytest.raises(ConfigError, match="must be a multires_q Plant"):
        multires_q.learn(toys.plane, goal=1.0, band=0.1)
    with pytest.raises(ConfigError, match="seeds must be a count or consecutive integers"):
        multires_q.learn(plant, goal=1.0, band=0.1, seeds=[0, 2])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"lower": [1, 0]}, "learn: lower/upper for x: need lower < upper, got [1.0, 1.0]"),
    ({"upper": [2, 1]}, "learn: lower/upper: axis 'x' spans [0, 2], outside the bounds plant "
                        "'unit_square' declares, [0, 1]"),
    ({"h": [0.1, 0.1, 0.1]}, "learn: h needs one value per axis ['x', 'y'], got [0.1, 0.1, 0.1]"),
    ({"axes": []}, "learn: axes must name at least one axis of plant 'unit_square' ['x', 'y'], "
                   "each once, got []"),
    ({"axes": ["x", "x"]}, "learn: axes must name at least one axis of plant 'unit_square' "
                           "['x', 'y'], each once, got ['x', 'x']"),
    ({"axes": ["x"]}, "learn: plant 'unit_square': axes ['y'] are neither state axes (axes=) "
                      "nor given a value (fixed=)"),
    ({"axes": ["x"], "fixed": {"y": 2}}, "learn: fixed={'y': 2} is outside the bounds plant "
                                         "'unit_square' declares, [0, 1]"),
])
def test_learn_names_its_own_arguments_and_the_plants_axes(kwargs, message):
    from multires_q.experiment.api import make_config

    with pytest.raises(ConfigError) as info:
        make_config(toys.UNIT_SQUARE, goal=1.0, band=0.1, **kwargs)
    assert str(info.value) == message


def test_learn_shows_the_command_lines_progress_bars_when_asked(capsys, tmp_path):
    import multires_q

    tiny = dict(goal=1.0, band=0.1, h=0.25, g_f=0.5, M=2, seeds=1,
                **{"agent.episodes_per_level": 200, "evaluation.runs": 10,
                   "evaluation.ceiling_runs": 10, "panel.use_cache": False})
    multires_q.learn(toys.UNIT_SQUARE, run_dir=tmp_path / "quiet", **tiny)
    assert "level 1/2" not in capsys.readouterr().err  # a library is silent by default
    multires_q.learn(toys.UNIT_SQUARE, run_dir=tmp_path / "bars", progress=True, **tiny)
    err = capsys.readouterr().err
    assert "level 1/2: 100%" in err and "level 2/2: 100%" in err  # (the ceiling's: after 3 s)


def test_the_min_drag_experiment_at_a_tiny_size_ends_near_its_brute_force_minimum(
        tmp_path, panel_cache, monkeypatch):
    from hydra import compose, initialize_config_dir

    from multires_q.experiment import cli, optimum

    schema.register_configs()
    overrides = ["experiment=min_drag", f"panel.cache_dir={panel_cache}", "progress=false",
                 "compile_cache_dir=null", "agent.episodes_per_level=2000",
                 "agent.record_every=1000", "num_seeds=2", "evaluation.runs=100",
                 "evaluation.ceiling_runs=500", "evaluation.optimum_h=[0.1,0.1]"]
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        dcfg = compose(config_name="config", overrides=overrides)
    monkeypatch.setattr(cli, "configure_process", lambda: None)  # conftest did it (float64)
    cli.run_from_dictconfig(dcfg, tmp_path)
    doc = json.loads((tmp_path / "summary.json").read_text())
    opt = doc["optimum"]
    assert doc["plant"]["name"] == "neuralfoil" and opt["output"] == "c_d"
    assert doc["composite_success"]["mean"] >= 0.9 and doc["optimal_policy"]["composite"]
    # The pruned brute force finds the same minimum and goal set as the whole lattice.
    cfg = validation.from_dictconfig(dcfg)
    whole = optimum.brute_force_minimum(cfg, goal_table(cfg).table, "c_d", opt["goal_band"],
                                        [0.1, 0.1], coarse=1)
    ref = opt["reference"]
    assert ref["evaluated"] < whole["evaluated"] == ref["lattice_points"] == 51 * 61
    assert (ref["minimum"], ref["at"], ref["goal_set_points"]) == (
        whole["minimum"], whole["at"], whole["goal_set_points"])
    assert ref["on_faces"] == []  # the minimum of c_d along c_l = 0.2 lies inside the box
    for row in opt["seeds"]:
        assert row["ended_at_goal"] > 0.9
        # The finest goals are the cheapest of the goal set; the lattice minimum is at 0.1
        # spacing, so an end may even be below it.
        assert row["min"] >= ref["minimum"] * 0.99 and row["mean_excess"] < 0.01


def test_the_panel_plant_takes_a_richardson_pair_of_panel_counts():
    from multires_q.plants.panel import panel_counts

    assert panel_counts(None) == (64, 128) and panel_counts(200) == 200
    assert panel_counts([200, 400]) == (200, 400)
    for bad, needle in (([400, 200], r"needs N1 < N2, got \[400, 200\]"),
                        ([200], r"a pair \[N1, N2\]"), ([200, 33], "even integer")):
        with pytest.raises(ConfigError, match=needle):
            panel_counts(bad, "panel.n_panels")
