"""The inter-sample model from a probe-oversampled sweep: a plant unlike the rig, recovered from data."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from spindle_control.identification import identify
from spindle_control.inter_sample import PROBE_SOURCE, InterSampleModel, fit_inter_sample_model
from spindle_control.plant_model import IdentificationError
from spindle_control.sweep import SweepConfig, sweep_voltage_v
from spindle_control.sweep_recorder import SweepRecorder
from spindle_control.zoh_equivalent import MODEL_SOURCE

pytestmark = pytest.mark.scenario

TS, M = 1e-3, 10


def _plant(mode1_hz=410.0, zeta1=0.08, mode2_hz=1650.0, zeta2=0.04, share2=0.15, lag_s=3e-4, gain=0.1,
           delay_steps=7):
    """Amplifier lag + two modes + dead time, integrated exactly at Ts / M: (Phi, Gamma, C, delay)."""
    w1, w2 = 2 * math.pi * mode1_hz, 2 * math.pi * mode2_hz
    a = np.zeros((5, 5))
    a[0, 0] = -1.0 / lag_s
    a[1, 2] = a[3, 4] = 1.0
    a[2, :3] = [w1 * w1 * (1 - share2) * gain, -w1 * w1, -2 * zeta1 * w1]
    a[4, [0, 3, 4]] = [w2 * w2 * share2 * gain, -w2 * w2, -2 * zeta2 * w2]
    b = np.zeros((5, 1))
    b[0, 0] = 1.0 / lag_s
    aug = np.zeros((6, 6))
    aug[:5, :5], aug[:5, 5:] = a * TS / M, b * TS / M
    e = expm(aug)
    return e[:5, :5], e[:5, 5], np.array([0.0, 1.0, 0.0, 1.0, 0.0]), delay_steps


def _simulate(plant, u, noise_um=0.0, seed=0):
    """Sub-step output (N, M): row k = the M readings within the period closed by sample k."""
    phi, gam, c, d = plant
    held = np.repeat(u, M)
    drive = np.r_[np.zeros(d), held[:held.size - d]]
    x, out = np.zeros(5), np.empty(held.size)
    for n, v in enumerate(drive):
        x = phi @ x + gam * v
        out[n] = c @ x
    ys = np.vstack([np.zeros(M), out.reshape(-1, M)[:-1]])       # sample k closes period k - 1
    rng = np.random.default_rng(seed)
    return ys + noise_um * rng.standard_normal(ys.shape)


def _true_model(plant) -> InterSampleModel:
    """Taps from the noise-free step response: g_j[m] = S(m Ts + tau_j) - S((m - 1) Ts + tau_j)."""
    step = _simulate(plant, np.ones(200))[1:]          # row m: S(m Ts + tau_j)
    taps = np.diff(np.vstack([np.zeros(M), step]), axis=0)[:120].T
    return InterSampleModel(taps, TS)


@pytest.fixture(scope="module")
def fitted():
    plant = _plant()
    u = sweep_voltage_v(SweepConfig())
    ys = _simulate(plant, u, noise_um=0.05) + 0.3 * np.sin(2 * math.pi * 10.0 * np.arange(u.size) * TS)[:, None]
    return plant, u, ys, fit_inter_sample_model(u, ys, TS, spindle_hz=10.0)


def test_the_response_between_the_samples_is_recovered(fitted):
    plant, _, _, model = fitted
    true = _true_model(plant)
    assert model.phases == M and model.fit_pct > 95.0
    for rpm in (2000.0, 3000.0, 5000.0):
        w = 2 * math.pi * rpm / 60.0
        harmonics = int(0.45 / TS / (rpm / 60.0))
        taus, k_fit = model.kernel_table(w, harmonics)
        _, k_true = true.kernel_table(w, harmonics)
        assert np.max(np.abs(k_fit - k_true)) < 0.02, rpm
        h = np.arange(1, harmonics + 1) * w
        assert np.allclose(model.baseband_response(h), true.baseband_response(h), rtol=0.02, atol=2e-3)
    assert np.max(np.abs(model.alias_fir() - true.alias_fir())) < 2e-3
    # dead time: 7 sub-steps (0.7 ms) plus the lag's rise
    assert 0.7e-3 < model.delay_s(0.05) < 1.0e-3
    assert abs(model.delay_s(0.05) - true.delay_s(0.05)) < 0.05e-3


def test_interpolation_between_the_probe_instants_matches_the_continuous_response():
    # a plant sampled at 2 M per period: the model fitted on every other instant predicts the others
    fine = _plant(delay_steps=7)
    true = _true_model(fine)
    coarse = InterSampleModel(true.taps[1::2], TS)        # instants 2/10, 4/10, .., 10/10 of the period
    w = 2 * math.pi * 3000.0 / 60.0
    odd = true.phase_times_s[0::2]
    got = coarse.response_at(w * np.arange(1, 6), odd)
    want = np.array([[complex(np.sum(true.taps[j] * np.exp(-1j * np.arange(true.taps.shape[1]) * h * w * TS)))
                      for j in range(0, M, 2)] for h in range(1, 6)])
    assert np.max(np.abs(got - want)) < 0.03 * np.max(np.abs(want))


def test_identify_without_probe_oversampling_none_or_the_models_zoh_equivalent():
    plant = _plant()
    u = sweep_voltage_v(SweepConfig())
    ys = _simulate(plant, u, noise_um=0.05)
    res = identify(u, ys[:, -1], SweepConfig())
    assert res.inter_sample is None and any("no inter-sample model" in n for n in res.notes)
    res = identify(u, ys[:, -1], SweepConfig(zoh_inter_sample=True))
    assert res.inter_sample is not None and res.inter_sample.source == MODEL_SOURCE
    assert any("ZOH equivalent" in n for n in res.notes)
    res = identify(u, ys[:, -1], SweepConfig(), y_sub_um=ys)
    assert res.inter_sample is not None and res.inter_sample.fit_pct >= res.model.fit_pct - 2.0
    assert res.inter_sample.source == PROBE_SOURCE


def test_recorder_keeps_sub_samples_and_drops_a_missing_first_row():
    rec = SweepRecorder(TS)
    rec.start(SweepConfig(duration_s=1.0), 600.0)
    for k in range(SweepConfig(duration_s=1.0).samples):
        rec.record(rec.next_voltage_v(600.0), 0.0, None if k == 0 else np.full(M, float(k)))
    u, y, ys, cfg, hz = rec.take()
    assert ys.shape == (u.size, M) and np.all(np.isnan(ys[0])) and ys[5, 0] == 5.0
    rec.start(SweepConfig(duration_s=1.0), 600.0)
    for k in range(SweepConfig(duration_s=1.0).samples):
        rec.record(rec.next_voltage_v(600.0), 0.0, None if k % 2 else np.zeros(M))
    assert rec.take()[2] is None                          # half the samples without: not used


def test_bad_input_is_refused_clearly(fitted):
    _, u, ys, _ = fitted
    with pytest.raises(IdentificationError, match="probe sub-samples"):
        fit_inter_sample_model(u, ys[:, :1])
    bad = ys.copy()
    bad[::3] = np.nan
    with pytest.raises(IdentificationError, match="lack finite probe sub-samples"):
        fit_inter_sample_model(u, bad)
    with pytest.raises(IdentificationError, match="taps"):
        InterSampleModel(np.zeros(5))
    with pytest.raises(IdentificationError, match="malformed"):
        InterSampleModel.from_dict({"gain_um_per_v": 0.1})


def test_alias_fir_is_exact_at_the_learned_harmonics():
    # H_c holds fractional delays that no short FIR follows up to Nyquist; at the harmonics it must be right
    model = _true_model(_plant(lag_s=3.5e-4, delay_steps=4, share2=0.14, mode2_hz=1600.0))
    for rpm, harmonics in ((3000.0, 9), (5000.0, 5), (1500.0, 19)):
        h = 2 * math.pi * rpm / 60.0 * np.arange(1, harmonics + 1)
        zinv = np.exp(-1j * h * TS)
        want = zinv * np.polyval(model.taps[-1][::-1], zinv) - model.baseband_response(h)
        a = model.alias_fir(h)
        got = np.array([np.sum(a * z ** np.arange(1, a.size + 1)) for z in zinv])
        assert np.max(np.abs(got - want)) < 2e-3 * np.min(np.abs(model.baseband_response(h))), rpm
