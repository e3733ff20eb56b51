"""The chapter-4 equations on synthetic data with known answers (no camera)."""
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision_ps import lighting, photometric as ph
from vision_ps import ps_equations as pse
from vision_ps.albedo import scaled_sd
from vision_ps.integration import detrend, frankot_chellappa, frankot_chellappa_1d
from vision_ps.registration import (displacement_mm, displacement_px, overlap, shift_from_counts,
                                    shift_profile)

pytestmark = pytest.mark.unit

slopes = st.floats(-0.05, 0.05)


@settings(max_examples=60, deadline=None)
@given(p=st.lists(slopes, min_size=5, max_size=40), zen=st.floats(60, 85),
       albedo=st.floats(0.05, 1.0), tau1=st.sampled_from([0.0, 20.0, 30.0]),
       tau2=st.sampled_from([180.0, 150.0, 200.0]))
def test_two_image_gradient_inverts_lambert(p, zen, albedo, tau1, tau2):
    """Eq. 4.7 recovers p exactly from eq. 4.5 intensities (q = 0), whatever the albedo."""
    p = np.array(p)
    i1 = lighting.lambert(p, 0.0, zen, tau1, albedo)
    i2 = lighting.lambert(p, 0.0, zen, tau2, albedo)
    np.testing.assert_allclose(pse.ps_gradient(i1, i2, zen, tau1, tau2), p, atol=1e-12)


def test_two_image_gradient_rejects_same_cosine():
    with pytest.raises(ph.PSError, match="cos"):
        pse.ps_gradient([1.0], [1.0], 80, 90, 270)


def test_diffuse_fraction_scales_the_ps_gradient():
    """The sub-surface term of ``lambert`` scales eq. 4.7 by (1 - kappa): why heights need a scale."""
    p = np.linspace(-0.02, 0.02, 11)
    i1 = lighting.lambert(p, 0.0, 80, 0, 0.7, diffuse_fraction=0.25)
    i2 = lighting.lambert(p, 0.0, 80, 180, 0.7, diffuse_fraction=0.25)
    # (1 - kappa) p / (1 - kappa + kappa sqrt(1 + p^2)): 0.75 p to 1e-4 at these slopes
    np.testing.assert_allclose(pse.ps_gradient(i1, i2), 0.75 * p, rtol=1e-4)


def test_sfs_gradient_exact_for_uniform_albedo_and_small_slopes():
    """Eq. 4.10 is eq. 4.9 inverted: exact when sqrt(1 + p^2) ~ 1 and I_o rho = 1."""
    x = np.linspace(0, 1, 200)
    p = 0.01 * np.sin(2 * np.pi * 5 * x)
    i = lighting.lambert(p, 0.0, 80, 0) * np.sqrt(1 + p * p)  # eq. 4.9 (no normalisation)
    np.testing.assert_allclose(pse.sfs_gradient(i, 80, 0, normalise_mean=False), p, atol=1e-12)
    # With an unknown constant albedo the mean normalisation restores it (mean slope ~ 0).
    np.testing.assert_allclose(pse.sfs_gradient(0.6 * i, 80, 0), p, atol=2e-4)


@settings(max_examples=40, deadline=None)
@given(p=slopes, q=slopes, rho=st.floats(0.05, 1.0), zen=st.floats(60, 85))
def test_composite_albedo_recovers_rho(p, q, rho, zen):
    """Eq. 4.4: |[s]^-1 I| = rho I_o for any normal (three non-coplanar lights)."""
    az = (0.0, 150.0, 180.0)
    imgs = [np.full((2, 2), lighting.lambert(p, q, zen, a, rho), np.float32) for a in az]
    eta = pse.composite_albedo(imgs, zen, az)
    np.testing.assert_allclose(eta, rho, rtol=2e-5)


def test_composite_albedo_needs_three_non_coplanar_lights():
    with pytest.raises(ph.PSError, match="3"):
        pse.composite_albedo([np.ones((2, 2))] * 2)
    with pytest.raises(ph.PSError, match="singular"):
        pse.composite_albedo([np.ones((2, 2))] * 3, 80, (0, 180, 0))


@settings(max_examples=50, deadline=None)
@given(v=st.lists(st.floats(0, 1), min_size=2, max_size=200))
def test_scaled_sd_of_any_field_is_at_most_half(v):
    """Section 4.5 scaling puts the data in [0, 1]: the SD cannot exceed 0.5 (sample SD: a hair
    more for tiny N).  Table 4.1's 0.5234 (ramin sample 4) is therefore not a measurable value."""
    v = np.array(v) + 1e-3
    n = v.size
    assert scaled_sd(v) <= 0.5 * math.sqrt(n / (n - 1)) + 1e-12


def test_scaled_sd_definition():
    v = np.array([1.0, 2.0, 3.0, 4.0])
    assert scaled_sd(v) == pytest.approx(np.std(v / 4, ddof=1))


def test_frankot_chellappa_1d_integrates_exactly():
    """Section 4.2.4 in 1-D: FFT integration recovers a periodic and a tilted profile."""
    n, dx = 512, 0.04
    x = dx * np.arange(n)
    period = n * dx / 8
    z = 3e-3 * np.sin(2 * np.pi * x / period)
    p = np.gradient(z, dx)
    p = 3e-3 * 2 * np.pi / period * np.cos(2 * np.pi * x / period)
    plain = frankot_chellappa_1d(p, dx, extension=None)
    np.testing.assert_allclose(plain, z - z.mean(), atol=1e-9)
    ramp = 1e-3 * x  # non-periodic: the odd extension keeps it, the plain FFT loses it
    got = frankot_chellappa_1d(np.full(n, 1e-3), dx)
    np.testing.assert_allclose(got, ramp - ramp.mean(), atol=1e-5)
    assert np.ptp(frankot_chellappa_1d(np.full(n, 1e-3), dx, extension=None)) < 1e-12


def test_frankot_chellappa_2d_on_integrable_field():
    y, x = np.mgrid[0:64, 0:64] * 0.1
    z = np.sin(2 * np.pi * x / 6.4) * np.cos(2 * np.pi * y / 3.2)
    p = 2 * np.pi / 6.4 * np.cos(2 * np.pi * x / 6.4) * np.cos(2 * np.pi * y / 3.2)
    q = -2 * np.pi / 3.2 * np.sin(2 * np.pi * x / 6.4) * np.sin(2 * np.pi * y / 3.2)
    np.testing.assert_allclose(frankot_chellappa(p, q, 0.1, 0.1), z - z.mean(), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(a=st.lists(st.floats(-10, 10), min_size=3, max_size=50), k=st.floats(0.1, 5), c=st.floats(-3, 3))
def test_correlation_is_corr2(a, k, c):
    """Eq. 4.13 equals numpy's Pearson coefficient and is invariant to scale and offset."""
    a = np.array(a)
    if np.ptp(a) < 1e-6:
        return
    b = np.sin(a) + 0.1 * a
    if np.ptp(b) < 1e-6:
        return
    assert pse.correlation(a, b) == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-9)
    assert pse.correlation(a, k * a + c) == pytest.approx(1.0, abs=1e-9)


def test_encoder_registration_equations():
    assert displacement_mm(10.0, 11.5) == 1.5  # eq. 4.14
    assert displacement_px(1.5, 24.0) == 36.0  # eq. 4.15
    assert shift_from_counts(100) == pytest.approx(24.25)  # section 4.6.1's 0.2425 px/count
    assert overlap(100, 10.5) == (0, 89)  # columns 0..88 have j + D <= 99
    assert overlap(100, -10.5) == (11, 89)
    prof = np.arange(100.0) ** 2
    np.testing.assert_allclose(shift_profile(np.arange(100.0), 10.25, 0, 5), 10.25 + np.arange(5))
    assert shift_profile(prof, 3.0, 0, 4)[1] == 16.0


def test_detrend_removes_form_only():
    t = np.linspace(0, 10, 500)
    marks = np.cos(2 * np.pi * t)
    np.testing.assert_allclose(detrend(marks + 3 + 0.5 * t, 1), detrend(marks, 1), atol=1e-12)


def test_undistortion_k1_equals_brown_with_zero_higher_terms():
    """eq. 4.12 is eq. 4.11 with k2 = k3 = p1 = p2 = 0, both through cv2.undistort."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (120, 160), dtype=np.uint8)
    k = pse.default_camera_matrix(160, 120, (300.0, 300.0))
    a = pse.undistort(img, k, [-0.1])
    b = pse.undistort(img, k, [-0.1, 0, 0, 0, 0])
    assert np.array_equal(a, b)
    c = pse.undistort(img, k, [-0.1, 0.05, 0.001, 0.0, 0.0])  # full Brown model differs
    assert not np.array_equal(a, c)


def test_undistortion_straightens_a_distorted_line():
    """A vertical line imaged through k1 bends; undistortion makes it straight again."""
    w, h = 400, 300
    k = pse.default_camera_matrix(w, h, (450.0, 450.0))
    d = np.array([-0.3, 0, 0, 0, 0])
    # Project the undistorted line x = 350 into the distorted image.
    ys = np.arange(0, h, 1.0)
    und = np.stack([np.full_like(ys, 370.0), ys], 1)
    norm = (und - k[:2, 2]) / k[0, 0]
    pts = cv2.projectPoints(np.hstack([norm, np.ones((ys.size, 1))]).reshape(-1, 1, 3),
                            np.zeros(3), np.zeros(3), k, d)[0].reshape(-1, 2)
    img = np.zeros((h, w), np.float32)
    for (px, py) in pts:
        if 0 <= py < h:
            img[int(round(py)), int(round(px))] = 255
    bent = np.ptp(np.argmax(img, axis=1)[img.max(axis=1) > 0])
    fixed = pse.undistort(img, k, d)
    cols = np.argmax(fixed, axis=1)[fixed.max(axis=1) > 50]
    assert bent >= 5
    # Straight at x = 370 again (up to the rounding of the drawn pixels).
    assert np.percentile(np.abs(cols - 370), 95) <= 1 and np.ptp(cols) < bent / 2


def test_full_brown_model_undoes_eq_4_11_written_out():
    """Eq. 4.11 by hand (radial k1 k2 k3, tangential p1 p2) moves a grid of dots; pse.undistort with the
    same coefficients puts every dot back where the ideal pinhole camera sees it (< 0.1 px)."""
    w, h = 480, 360
    k = pse.default_camera_matrix(w, h, (500.0, 500.0))
    k1, k2, p1, p2, k3 = -0.25, 0.08, 0.002, -0.0015, -0.01
    ideal = np.array([(x, y) for x in np.arange(60.0, w - 50, 60) for y in np.arange(50.0, h - 40, 50)])
    x, y = ((ideal - k[:2, 2]) / [k[0, 0], k[1, 1]]).T
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)     # eq. 4.11
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    seen = np.c_[xd * k[0, 0] + k[0, 2], yd * k[1, 1] + k[1, 2]]
    rows, cols = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w), np.float64)
    for cx, cy in seen:                                               # soft dots, sub-pixel centres
        img += np.exp(-((cols - cx) ** 2 + (rows - cy) ** 2) / (2 * 1.5 ** 2))
    fixed = pse.undistort(img.astype(np.float32), k, [k1, k2, p1, p2, k3])
    for ux, uy in ideal:
        r0, c0 = int(round(uy)), int(round(ux))
        win = fixed[r0 - 6:r0 + 7, c0 - 6:c0 + 7].astype(np.float64)
        wr, wc = np.mgrid[r0 - 6:r0 + 7, c0 - 6:c0 + 7]
        centre = np.array([(win * wc).sum(), (win * wr).sum()]) / win.sum()
        assert np.hypot(*(centre - (ux, uy))) < 0.1, (ux, uy, centre)
    moved = np.hypot(*(seen - ideal).T)
    assert moved.max() > 5.0          # the distortion was not negligible
