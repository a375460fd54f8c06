"""The viscous plant: NeuralFoil on NACA sections, against aerosandbox's own chain of calls.

neuralfoil comes with the `test` extra, so these tests fail (not skip) where it is missing.
"""

from __future__ import annotations

import aerosandbox as asb
import neuralfoil
import numpy as np
import pytest
from aerosandbox.geometry.airfoil.airfoil_families import get_NACA_coordinates

from multires_q.core.errors import ConfigError
from multires_q.plants import kulfan
from multires_q.plants import neuralfoil as nf_plant
from multires_q.plants.base import PlantTable
from multires_q.plants.neuralfoil import NeuralFoilPlant

# (t, m, p) as fractions of chord: symmetric, the pinned 2412, aft and negative camber, thick
SHAPES = np.array([[0.12, 0.0, 0.4], [0.12, 0.02, 0.4], [0.18, 0.05, 0.7], [0.08, -0.03, 0.25],
                   [0.30, 0.01, 0.5]])


@pytest.fixture(scope="module")
def plant():
    return NeuralFoilPlant()


def test_naca_2412_at_zero_alpha_gives_the_pinned_viscous_coefficients(plant):
    c_l, c_d, c_m, confidence = plant.evaluate(np.array([[12.0, 2.0, 0.4, 0.0]]))[0]
    # NeuralFoil 0.3.3, large model, Re 1e6 (docs/plants.md); the panel table gives c_l 0.260
    assert round(c_l, 3) == 0.242 and round(c_d, 4) == 0.0056
    assert round(c_m, 3) == -0.052 and round(confidence, 2) == 0.96


def test_naca_coordinates_are_aerosandboxs_bit_for_bit():
    ours = kulfan.naca_coordinates(*SHAPES.T)
    for (t, m, p), coords in zip(SHAPES, ours, strict=True):
        ref = get_NACA_coordinates(max_camber=m, camber_loc=p, thickness=t)
        np.testing.assert_array_equal(coords, ref)


def test_the_batched_kulfan_fit_is_aerosandboxs_per_airfoil_fit():
    fit = kulfan.fit_naca(*SHAPES.T)
    for i, (t, m, p) in enumerate(SHAPES):
        norm = asb.Airfoil(coordinates=get_NACA_coordinates(
            max_camber=m, camber_loc=p, thickness=t)).normalize(return_dict=True)
        ref = norm["airfoil"].to_kulfan_airfoil(n_weights_per_side=8,
                                                normalize_coordinates=False).kulfan_parameters
        for key, value in fit.parameters().items():
            ours = value[:, i] if value.ndim == 2 else value[i]
            np.testing.assert_allclose(ours, ref[key], rtol=0, atol=1e-12, err_msg=key)
        assert fit.rotation_deg[i] == pytest.approx(float(norm["rotation_angle"]), abs=1e-12)
        assert fit.scale[i] == pytest.approx(norm["scale_factor"], abs=1e-14)


def test_the_plant_is_neuralfoils_get_aero_from_airfoil(plant):
    alphas = np.array([-4.0, 0.0, 3.0, 7.0, 1.5])
    pts = np.column_stack([SHAPES[:, 0] * 100, SHAPES[:, 1] * 100, SHAPES[:, 2], alphas])
    for (t, m, p), alpha, row in zip(SHAPES, alphas, plant.evaluate(pts), strict=True):
        ref = neuralfoil.get_aero_from_airfoil(
            asb.Airfoil(coordinates=get_NACA_coordinates(max_camber=m, camber_loc=p,
                                                         thickness=t)),
            alpha=alpha, Re=1e6, model_size="large")
        want = [ref[k][0] for k in ("CL", "CD", "CM", "analysis_confidence")]
        np.testing.assert_allclose(row, want, rtol=0, atol=1e-12)


def test_a_batch_equals_its_points_one_at_a_time_and_in_chunks(plant, monkeypatch):
    rng = np.random.default_rng(3)
    shapes = np.array([[12.0, 2.0, 0.4], [14.0, 0.0, 0.4], [10.0, 4.5, 0.6]])
    pts = np.column_stack([shapes[rng.integers(0, 3, 23)], rng.uniform(-3, 6, 23)])
    whole = plant.evaluate(pts)
    assert whole.shape == (23, 4) and whole.dtype == np.float64
    singles = np.concatenate([plant.evaluate(p[None]) for p in pts])
    np.testing.assert_allclose(whole, singles, rtol=0, atol=1e-13)
    monkeypatch.setattr(nf_plant, "CHUNK", 5)
    np.testing.assert_allclose(plant.evaluate(pts), whole, rtol=0, atol=1e-13)
    assert plant.evaluate(np.empty((0, 4))).shape == (0, 4)


def test_the_identity_fixes_every_setting_and_caches_the_table(plant, tmp_path):
    ident = plant.identity()
    for part in ("neuralfoil=0.3.3", "model_size=large", "reynolds=1000000.0", "mach=0.0",
                 "n_crit=9.0", "weights_per_side=8"):
        assert part in ident
    others = [NeuralFoilPlant(reynolds=5e5), NeuralFoilPlant(model_size="xlarge"),
              NeuralFoilPlant(n_crit=7.0)]
    assert len({ident, *(o.identity() for o in others)}) == 4
    table = PlantTable(plant, ("camber", "alpha_deg"), {"thickness": 12.0,
                                                        "camber_position": 0.4}, str(tmp_path))
    pts = np.array([[2.0, 0.0], [1.0, 2.0]])
    first = table(pts, ("c_d", "c_l"))
    assert list(tmp_path.rglob("*")), "nothing was cached"
    np.testing.assert_array_equal(table(pts, ("c_d", "c_l")), first)
    np.testing.assert_array_equal(first, plant.evaluate(table.plant_points(pts))[:, [1, 0]])


@pytest.mark.parametrize("setting, value", [("reynolds", -1e6), ("reynolds", float("nan")),
                                            ("reynolds", "high"), ("mach", 0.3),
                                            ("model_size", "huge"), ("n_crit", 0.0)])
def test_a_bad_setting_is_refused_naming_the_setting_and_value(setting, value):
    with pytest.raises(ConfigError, match=rf"plant\.{setting}.*{value!r}".replace("(", r"\(")):
        NeuralFoilPlant(**{setting: value})


def test_a_missing_neuralfoil_package_says_how_to_install_it(monkeypatch):
    monkeypatch.setattr(nf_plant.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ConfigError, match=r"pip install -e '\.\[viscous\]'"):
        NeuralFoilPlant()
