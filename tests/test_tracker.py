"""Run tracking, read back as a user would: with MLflow's client and TensorBoard's reader.

The end-to-end checks read the session's smoke sweep (conftest `sweep`: `tracker=mlflow`,
killed after its first job and restarted), so no sweep is run here; the rest are direct calls
on a temporary store.
"""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import mlflow_runs, tensorboard_scalars

from multires_q.core.errors import ConfigError
from multires_q.experiment.provenance import config_fingerprint
from multires_q.reporting import aggregate, scalars, tracker
from multires_q.settings import schema, validation


def runs_by_g_f(sweep) -> dict[float, object]:
    (runs,) = mlflow_runs(sweep.dir).values()  # one experiment for the whole multirun
    return {float(r.data.params["discretization.g_f"]): r for r in runs}


def job_summaries(sweep) -> dict[float, dict]:
    out = {}
    for path in aggregate.summary_paths(sweep.dir):
        data = json.loads(path.read_text())
        out[data["config"]["discretization"]["g_f"]] = data
    return out


def client_of(sweep):
    from mlflow import MlflowClient

    return MlflowClient(f"sqlite:///{sweep.dir / 'mlflow.db'}")


@pytest.mark.slow
def test_a_restarted_sweep_is_one_experiment_with_one_run_per_job_tagged_with_its_overrides(
        sweep):
    (name,) = mlflow_runs(sweep.dir)
    assert name == "smoke"  # the config's name
    runs = runs_by_g_f(sweep)
    assert sorted(runs) == [0.25, 0.5]  # the first job, logged before the kill, not twice
    for g_f, run in runs.items():
        tags = run.data.tags
        assert run.info.status == "FINISHED" and tags["multires_q.logged"] == "true"
        assert f"discretization.g_f={g_f}" in tags["hydra.overrides.task"].split(",")
        assert tags["override.discretization.g_f"] == str(g_f)
        assert tags["hydra.override_dirname"].startswith(f"discretization.g_f={g_f},")
        assert tags["multires_q.fingerprint"] == job_summaries(sweep)[g_f]["config_fingerprint"]


@pytest.mark.slow
def test_each_run_holds_the_config_as_params_and_the_summary_as_metrics_with_unique_steps(
        sweep):
    client, summaries = client_of(sweep), job_summaries(sweep)
    for g_f, run in runs_by_g_f(sweep).items():
        summary, params = summaries[g_f], run.data.params
        assert params["agent.episodes_per_level"] == "200" and params["num_seeds"] == "1"
        assert params["discretization.h"] == "[1.0, 0.5]"  # lists as JSON
        for lvl in summary["levels"]:
            history = client.get_metric_history(run.info.run_id, f"level_{lvl['level']}/success")
            assert sorted((m.step, m.value) for m in history) == [
                (row[0], row[1]) for row in lvl["success_curve"]]  # one value per episode
        metrics = run.data.metrics
        assert metrics["composite/success"] == summary["composite_success"]["mean"]
        assert metrics["composite/ceiling"] == summary["optimal_policy"]["composite"]["mean"]
        assert metrics["states/multiresolution"] == summary["multiresolution"]["states"]
        assert metrics["timings_s/total"] > 0


@pytest.mark.slow
def test_each_run_has_the_figures_summary_and_hydra_config_as_artifacts(sweep):
    client = client_of(sweep)
    for g_f, run in runs_by_g_f(sweep).items():
        names = {a.path for a in client.list_artifacts(run.info.run_id)}
        assert {"summary.json", "fig6_success.png", "fig7_value_policy.png", "hydra"} <= names
        hydra = {a.path for a in client.list_artifacts(run.info.run_id, "hydra")}
        assert "hydra/overrides.yaml" in hydra
        local = client.download_artifacts(run.info.run_id, "summary.json", str(sweep.dir.parent))
        assert json.loads(open(local).read())["config"]["discretization"]["g_f"] == g_f
    # Beside the database, and not taken by the aggregation for a job of the sweep.
    assert (sweep.dir / tracker.ARTIFACT_FOLDER).is_dir()
    assert len(aggregate.load_summaries(sweep.dir)) == 2


@pytest.mark.slow
def test_logging_a_job_again_adds_no_run_and_only_the_missing_metric_steps(sweep, tmp_path):
    # A copy of the sweep's store: its schema is made (creating one costs about 3 s).
    shutil.copy(sweep.dir / "mlflow.db", tmp_path / "mlflow.db")
    settings = schema.TrackerConfig(kind="mlflow")
    uri, artifacts = tracker.store_location(settings, root=tmp_path)
    client, experiment = tracker.mlflow_experiment(uri, "test", artifacts)  # a new experiment
    assert tracker.mlflow_experiment(uri, "test", artifacts)[1] == experiment  # found again
    series = {"level_1/success": [(100, 0.5), (200, 0.75), (300, 1.0)],
              "composite/success": [(0, 0.9)]}
    figure = tmp_path / "fig.png"
    figure.write_bytes(b"png")

    def log(points):
        return tracker.log_mlflow(client, experiment, key="k", scalars=points,
                                  params={"a": "1"}, tags={"t": "x"},
                                  artifacts=[(figure, None)], run_name="job")

    # A job killed while it was being logged: its first curve point only, not marked logged.
    run_id, _ = log({"level_1/success": series["level_1/success"][:1]})
    client.delete_tag(run_id, tracker.LOGGED)
    assert log(series) == (run_id, True)  # the same run, completed
    assert log(series) == (run_id, False)  # then nothing more
    (run,) = client.search_runs([experiment])
    history = client.get_metric_history(run_id, "level_1/success")
    assert sorted((m.step, m.value) for m in history) == series["level_1/success"]
    assert run.data.params == {"a": "1"} and run.data.tags["t"] == "x"
    assert [a.path for a in client.list_artifacts(run_id)] == ["fig.png"]
    assert artifacts.startswith("file://") and (tmp_path / "mlartifacts").is_dir()


def test_a_single_run_logs_into_outputs_and_a_given_uri_wins(tmp_path):
    settings = schema.TrackerConfig(kind="mlflow")
    uri, artifacts = tracker.store_location(settings, root=tmp_path / "outputs")
    assert uri == f"sqlite:///{tmp_path}/outputs/mlflow.db"
    assert artifacts == (tmp_path / "outputs" / "mlartifacts").as_uri()
    given = schema.TrackerConfig(kind="mlflow", uri="http://127.0.0.1:5000")
    assert tracker.store_location(given, root=tmp_path) == ("http://127.0.0.1:5000", None)


@pytest.mark.slow
def test_tensorboard_event_files_hold_the_summarys_series_and_are_written_once(sweep,
                                                                               tmp_path):
    summary = next(iter(job_summaries(sweep).values()))
    series = scalars.summary_scalars(summary)
    (tmp_path / "tensorboard.partial").mkdir()  # what a killed write leaves
    assert tracker.write_tensorboard(tmp_path, series) is True
    assert not (tmp_path / "tensorboard.partial").exists()
    read = tensorboard_scalars(tmp_path / "tensorboard")
    assert sorted(read) == sorted(series)
    for tag, points in series.items():  # TensorBoard keeps float32
        assert read[tag] == [(step, pytest.approx(value, rel=1e-6)) for step, value in points]
    assert tracker.write_tensorboard(tmp_path, series) is False  # already whole: no duplicate
    assert len(list((tmp_path / "tensorboard").iterdir())) == 1


def test_summary_series_are_curves_by_episode_and_single_numbers_at_step_zero():
    summary = {"levels": [{"level": 1, "states": 99, "success_curve": [[100, 0.5, 0.4, 0.6],
                                                                        [200, 1.0, 1.0, 1.0]]}],
               "composite_success": {"mean": 0.99, "lower": None, "upper": float("nan")},
               "optimal_policy": {"levels": [0.98], "composite": {"mean": 0.995}},
               "timings_s": {"total": 3.5, "levels_learning": [1.0, 2.0]}}
    series = scalars.summary_scalars(summary)
    assert series["level_1/success"] == [(100, 0.5), (200, 1.0)]
    assert series["level_1/success_upper"] == [(100, 0.6), (200, 1.0)]
    assert series["level_1/ceiling"] == [(0, 0.98)] and series["level_1/states"] == [(0, 99.0)]
    assert series["composite/success"] == [(0, 0.99)]
    assert "composite/success_lower" not in series and "composite/success_upper" not in series
    assert series["composite/ceiling"] == [(0, 0.995)]
    assert series["timings_s/levels_learning"] == [(1, 1.0), (2, 2.0)]


def test_params_are_the_flattened_config_with_long_values_cut_to_the_limit():
    params = scalars.flat_params({"a": {"b": 1, "c": [1, 2]}, "long": "x" * 50}, limit=10)
    assert params == {"a.b": "1", "a.c": "[1, 2]", "long": "xxxxxxx..."}
    assert len(params["long"]) == 10
    assert tracker.param_limit() >= 500


def test_the_tracker_settings_change_no_fingerprint_and_an_unknown_kind_is_refused():
    tracked = schema.Config(tracker=schema.TrackerConfig(kind="mlflow", experiment="x"))
    assert config_fingerprint(tracked) == config_fingerprint(schema.Config())
    with pytest.raises(ConfigError, match="tracker.kind must be one of"):
        validation.validate(schema.Config(tracker=schema.TrackerConfig(kind="wandb")))
