"""Filter, PCA geometry (Tables 5.2-5.9), network, training reproducibility, PyEMD config."""
import json
import math

import numpy as np
import pytest
from plant_sim import ecat

from defect_analysis import competitive as C
from defect_analysis import profile_analysis as A
from defect_analysis import diagnosis as D
from defect_analysis import emd as E
from defect_analysis import gaussian_filter as G
from defect_analysis import pca as P
from defect_analysis import training as T

pytestmark = pytest.mark.unit


def test_filter_kernel_and_transmission():
    assert abs(G.ALPHA - 0.4697) < 1e-4  # eq. 5.13
    w = G.gaussian_weights(0.001, 0.1)
    assert abs(w.sum() - 1) < 1e-12 and w.size == 101  # +-0.5 cut-off
    x = np.arange(0, 5, 0.001)
    for wavelength, expected in ((0.1, 0.5), (1.0, 1.0), (0.03, 0.0)):
        fx, fz = G.gaussian_filter(x, np.sin(2 * np.pi * x / wavelength), 0.1)
        assert abs(np.ptp(fz) / 2 - expected) < 0.02  # 50 % at the cut-off (ISO 16610-21)
    assert fx.size == x.size - 100  # half a cut-off discarded at each end
    fx, fz = G.gaussian_filter(x, np.full(x.size, 3.0), 0.1, ends="renormalise")
    assert fx.size == x.size and np.allclose(fz, 3.0)


def test_filter_rejects_bad_input():
    with pytest.raises(G.FilterError, match="uniform"):
        G.gaussian_filter([0, 0.01, 0.03, 0.04], [0, 0, 0, 0], 0.1)
    with pytest.raises(G.FilterError, match="cut-off"):
        G.gaussian_filter(np.arange(100) * 0.05, np.zeros(100), 0.1)
    with pytest.raises(G.FilterError, match="ends"):
        G.gaussian_filter(np.arange(100) * 0.01, np.zeros(100), 0.1, ends="pad")


def test_pyemd_is_configured_for_the_s_number():
    sifter = E.make_emd()
    assert (sifter.spline_kind, sifter.FIXE, sifter.FIXE_H, sifter.extrema_detection) == (
        "cubic", 0, 3, "simple")


def _pc(knives, rpm, feed, radius, vib_mm, per_rev, psi):
    s = ecat.simulate_surface(ecat.CuttingParams((radius,) * knives, feed, rpm, vib_mm * 1e3,
                                                 per_rev, psi), revs=8)
    x, z = ecat.resample_uniform(s, 0.01, exact=False)
    env = P.envelopes(x, z, 0.05)
    return P.pca_2x2(env)[:, 0], P.pca_3x3(env)


def _theory(knives, per_rev):
    c = abs(math.cos(math.pi * per_rev / knives))  # upper envelope = c x lower (pca.py)
    return np.array([c, 1.0]) / math.hypot(c, 1.0)


PCA_CASES = [("table_5_2_4knife_once", 4, 1.0), ("table_5_5_4knife_once_per_two", 4, 0.5),
             ("table_5_6_6knife_once", 6, 1.0), ("table_5_7_6knife_twice", 6, 2.0),
             ("table_5_8_10knife_once", 10, 1.0), ("table_5_9_10knife_once_per_two", 10, 0.5)]


@pytest.mark.parametrize("key,knives,per_rev", PCA_CASES)
def test_pca_tables_follow_the_geometry(thesis_tables, key, knives, per_rev):
    rows = thesis_tables["pca_tables"][key]["rows"]
    got = []
    for row in rows:
        rpm, feed, radius, vib_mm = row[:4]
        psi = row[4] if len(row) == 6 else -math.pi / 2
        got.append(_pc(knives, rpm, feed, radius, vib_mm, per_rev, psi)[0])
    got = np.array(got)
    assert np.abs(got - _theory(knives, per_rev)).max() < 0.02  # the geometry's value
    assert np.ptp(got[:, 0]) < 0.02  # "fairly constant for a particular type of defect"
    thesis = np.array([row[-1] for row in rows])
    # Where the thesis' digits do not follow from their parameters (e.g. 0.51 for Table 5.2,
    # 0.33-0.35 for Table 5.7 where the geometry gives 0.58 and 0.45), this documents it:
    print(key, "simulated", got[:, 0].round(4), "thesis", thesis[:, 0])
    if knives == 10:  # Tables 5.8-5.9 are reproduced to 0.015
        assert np.abs(got - thesis).max() < 0.015


def test_pca_twice_per_rev_on_four_knives_is_0_1_and_3x3_null_vector():
    pc2, pc3 = _pc(4, 3000, 300, 50, 0.003, 2.0, 0.0)  # Table 5.4 row 1
    assert np.allclose(pc2, [0, 1], atol=0.01)
    # mean = (upper + lower) / 2: the last 3x3 component is (1, 1, 2) / sqrt(6)
    assert np.allclose(pc3[:, 2], np.array([1, 1, 2]) / math.sqrt(6), atol=1e-6)


def test_tables_5_8_5_9_ten_knives_nearly_coincide():
    once = _pc(10, 2500, 600, 65, 0.005, 1.0, 0.0)[0]
    half = _pc(10, 2500, 600, 65, 0.005, 0.5, 0.0)[0]
    assert np.abs(once - half).max() < 0.02


def test_competitive_rule_and_persistence(tmp_path):
    rng = np.random.default_rng(0)
    centres = {"a": np.full(9, 0.2), "b": np.full(9, 0.8)}
    X = np.concatenate([c + 0.02 * rng.standard_normal((30, 9)) for c in centres.values()])
    y = ["a"] * 30 + ["b"] * 30
    net = C.CompetitiveNetwork(nodes_per_class=2, epochs=20, seed=1).fit(X, y)
    assert list(net.predict(X)) == y
    path = tmp_path / "net.json"
    net.save(path)
    again = C.CompetitiveNetwork.load(path)
    assert np.array_equal(again.weights_, np.round(net.weights_, 6))
    assert list(again.predict(X)) == y
    # eq. 5.11: one epoch, one input, one node moves by alpha towards it
    one = C.CompetitiveNetwork(nodes_per_class=1, learning_rate=0.5, epochs=1, seed=0)
    one.fit(np.array([[0.0] * 9, [1.0] * 9]), ["a", "a"])
    assert np.all((one.weights_ > 0) & (one.weights_ < 1))
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(C.ModelFileError):
        C.NetworkBank.load(tmp_path / "bad.json")


@pytest.mark.scenario
def test_training_is_reproducible_from_the_seed():
    a = T.generate_records(5, 40)
    assert a == T.generate_records(5, 40)
    assert a != T.generate_records(6, 40)
    bank1, stats = T.train(5, 36)
    bank2, _ = T.train(5, 36)
    for n in bank1.knife_counts:
        assert np.array_equal(bank1.network(n).weights_, bank2.network(n).weights_)
    assert stats["used"] > 0


def test_packaged_model():
    bank = D.load_model()
    assert bank.knife_counts == list(range(2, 11))
    assert bank.metadata["records"] >= 600 and bank.metadata["seed"] == 1
    raw = json.loads(D.DEFAULT_MODEL_PATH.read_text())
    assert raw["format"] == C.FORMAT and raw["version"] == 1


def test_observable_vibration_sampling_theorem():
    assert A.observable_vibration(2, 2.0, 3.0, 0.3) == (0.0, 0.0)
    rate, amp = A.observable_vibration(3, 2.0, 3.0, 0.3)
    assert rate == 1.0 and abs(amp - 3.0) < 1e-9
    rate, amp = A.observable_vibration(4, 2.0, 3.0, -math.pi / 2)  # Nyquist at its zero
    assert rate == 2.0 and amp < 1e-9
    assert abs(A.observable_vibration(6, 1.0, 3.0, 1.0)[1] - 3.0) < 1e-9


@pytest.mark.parametrize("kwargs,field", [
    (dict(height_um="nan"), "height_um[5]"),
    (dict(revs=1), "profile"),
    (dict(knives=0), "knives"),
    (dict(rpm=-1), "rpm"),
    (dict(feed_mm_s=float("inf")), "feed_mm_s"),
    (dict(radius_mm=1.0), "feed_mm_s"),
    (dict(feed_mm_s=6.0), "profile"),  # 0.03 mm pitch for 0.01 mm samples: too few per mark
])
def test_diagnose_input_errors(kwargs, field):
    s = ecat.simulate_surface(ecat.CuttingParams((75.0,) * 4, 600, 3000), revs=kwargs.pop("revs", 3))
    x, z = ecat.resample_uniform(s, 0.01, exact=False)
    if kwargs.pop("height_um", None) == "nan":
        z[5] = np.nan
    args = dict(knives=4, rpm=3000, feed_mm_s=600, radius_mm=75.0) | kwargs
    with pytest.raises(A.DiagnosisInputError) as info:
        D.diagnose(x, z, args["knives"], args["rpm"], args["feed_mm_s"], args["radius_mm"])
    assert info.value.field == field and "expected" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_a_hole_in_the_profile_is_refused_not_bridged():
    """A 1000 mm hole would be interpolated into a slow 'vibration' (0.03 oscillations per revolution)."""
    x = np.r_[np.arange(0.0, 30.0, 0.01), np.arange(1030.0, 1060.0, 0.01)]
    z = np.cos(2 * np.pi * x / 1.0)
    with pytest.raises(A.DiagnosisInputError, match=r"x_mm\[3000\].*no gap wider than half a cuttermark"):
        D.diagnose(x, z, 4, 3000.0, 200.0, 75.0)
