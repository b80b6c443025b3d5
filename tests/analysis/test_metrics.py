"""Metrics on small hand-made logs whose answers are known."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fjr_drake.analysis import metrics as m

T_DIST = 2.3  # s, the paper's disturbance start (docs/paper.md)


TOL = 1e-3  # rad


def _log_1ms(t_end: float = 4.0) -> np.ndarray:
    """Uniform 1 ms sample times as Drake's VectorLogSink writes them (k * 1e-3)."""
    return np.arange(round(t_end / 1e-3) + 1) * 1e-3


def _two_joints(row1, row2=None) -> np.ndarray:
    row1 = np.asarray(row1, dtype=float)
    row2 = np.zeros_like(row1) if row2 is None else np.asarray(row2, dtype=float)
    return np.vstack([row1, row2])


_T = np.array([0.0, 1.0, 2.0, 3.0])


_E = np.zeros((2, 4))


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def test_tracking_error_is_q_minus_q_desired():
    q = np.array([[1.0, 2.0, 3.0], [0.0, -1.0, 5.0]])
    q_d = np.array([[0.5, 2.5, 3.0], [1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(m.tracking_error(q, q_d), [[0.5, -0.5, 0.0], [-1.0, -2.0, 4.0]])


def test_rms_of_constant_error_is_its_magnitude():
    t = _log_1ms()
    e = _two_joints(np.full(t.size, 0.1), np.full(t.size, -0.1))
    assert m.rms_error(t, e) == pytest.approx(0.1, rel=1e-12)


def test_rms_pools_both_joints_and_all_samples():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    # joint 1 constant 3, joint 2 constant 4: sqrt((9 + 16) / 2)
    e = _two_joints([3.0] * 4, [4.0] * 4)
    assert m.rms_error(t, e) == pytest.approx(math.sqrt(12.5), rel=1e-12)
    # squares 1,1,1,1 and 0,0,0,0 over 8 entries: sqrt(4 / 8)
    e = _two_joints([1.0, -1.0, 1.0, -1.0])
    assert m.rms_error(t, e) == pytest.approx(math.sqrt(0.5), rel=1e-12)


def test_rms_window_starts_at_zero():
    t = np.array([-1.0, 0.0, 1.0])
    e = _two_joints([100.0, 2.0, 2.0], [100.0, 2.0, 2.0])
    assert m.rms_error(t, e) == pytest.approx(2.0, rel=1e-12)


def test_rms_of_huge_finite_error_does_not_overflow():
    t = np.array([0.0, 1.0, 2.0])
    e = _two_joints([1e200, -1e200, 1e200], [0.0, 0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert m.rms_error(t, e) == pytest.approx(1e200 / math.sqrt(2.0), rel=1e-12)


def test_rms_of_zero_error_is_zero():
    assert m.rms_error([0.0, 1.0], np.zeros((2, 2))) == 0.0


def test_final_error_is_largest_joint_error_at_last_sample():
    e = _two_joints([9.0, 0.0, 0.2], [-9.0, 0.0, -0.5])
    assert m.final_error(e) == 0.5


def test_peak_torque_is_max_abs_over_joints_and_samples():
    tau = np.array([[1.0, -3.0, 2.0], [0.5, 0.0, -2.5]])
    assert m.peak_torque(tau) == 3.0


def test_sample_at_t_dist_belongs_to_disturbance_window_not_motion():
    t = _log_1ms()
    k = int(np.flatnonzero(np.isclose(t, T_DIST))[0])
    row = np.where(t < t[k], 1.0, 2.0)
    row[k] = -5.0  # only the sample at t = t_dist is large
    e = _two_joints(row, 0.5 * row)
    assert m.max_error_motion(t, e) == 1.0
    assert m.peak_error_disturbance(t, e) == 5.0
    # the sample just before t_dist is in the motion window
    row[k - 1] = 7.0
    assert m.max_error_motion(t, _two_joints(row)) == 7.0
    assert m.peak_error_disturbance(t, _two_joints(row)) == 5.0


def test_boundary_is_robust_to_round_off_in_logged_times():
    # A logged time a few ulps below t_dist still counts as the sample at t_dist.
    t = np.array([0.0, 1.0, np.nextafter(T_DIST, 0.0), 3.0])
    e = _two_joints([1.0, 1.0, 5.0, 2.0])
    assert m.max_error_motion(t, e) == 1.0
    assert m.peak_error_disturbance(t, e) == 5.0


def test_t_dist_is_a_keyword_and_moves_the_windows():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = _two_joints([1.0, 2.0, 3.0, 4.0, 0.5])
    assert m.max_error_motion(t, e, t_dist=1.0) == 1.0
    assert m.peak_error_disturbance(t, e, t_dist=1.0) == 4.0
    assert m.max_error_motion(t, e, t_dist=3.5) == 4.0
    assert m.peak_error_disturbance(t, e, t_dist=3.5) == 0.5
    # default is the paper's 2.3 s
    assert m.max_error_motion(t, e) == 3.0
    assert m.peak_error_disturbance(t, e) == 4.0


def test_disturbance_window_may_be_the_last_sample_only():
    t = np.array([0.0, 1.0, 2.0])
    e = _two_joints([0.0, 3.0, -0.25])
    assert m.peak_error_disturbance(t, e, t_dist=2.0) == 0.25
    assert m.recovery_time(t, e, t_dist=2.0) == 0.0
    assert m.oscillations(t, e, t_dist=2.0) == 0


def test_recovery_time_of_decaying_exponentials():
    # e_j = c_j + A exp(-(t - t_dist) / T_j) after t_dist, so
    # dev(t) = A (exp(-s / T) - exp(-(t_end - t_dist) / T)) with s = t - t_dist,
    # and dev <= tol from s* = -T ln(tol / A + exp(-(t_end - t_dist) / T)) on.
    t = _log_1ms()
    s = t - T_DIST
    amp, t1, t2 = 0.1, 0.1, 0.2
    after = t >= T_DIST - 1e-12
    e1 = np.where(after, 0.3 + amp * np.exp(-s / t1), 1.0)
    e2 = np.where(after, -0.2 + amp * np.exp(-s / t2), -1.0)
    s_star = -t2 * math.log(TOL / amp + math.exp(-(4.0 - T_DIST) / t2))
    assert s_star == pytest.approx(0.917006, abs=1e-6)  # the slower joint 2 decides
    # first 1 ms sample at or after s*: 0.918 s after t_dist
    assert m.recovery_time(t, _two_joints(e1, e2)) == pytest.approx(0.918, abs=1e-9)
    # joint 1 alone: s* = 0.1 ln(100) ~ 0.4605 -> 0.461
    assert m.recovery_time(t, _two_joints(e1)) == pytest.approx(0.461, abs=1e-9)


def test_recovery_time_waits_for_the_last_excursion():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    # dev from t = 1: 0.5, 0.05, 0.3, 0, 0 -> inside the band at t = 2 but leaves it
    # again at t = 3; stays from t = 4 on -> 4 - 1 = 3 s.
    e = _two_joints([9.0, 0.5, 0.05, 0.3, 0.0, 0.0])
    assert m.recovery_time(t, e, t_dist=1.0, tol=0.1) == 3.0


def test_recovery_time_at_tol_counts_as_recovered():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    e = _two_joints([0.0, 0.25, 0.125, 0.0])  # exact binary fractions
    assert m.recovery_time(t, e, t_dist=1.0, tol=0.125) == 1.0
    assert m.recovery_time(t, e, t_dist=1.0, tol=0.124) == 2.0


def test_recovery_time_is_relative_to_final_error():
    # A constant offset after t_dist is "recovered" at once; final_error reports it.
    t = np.array([0.0, 1.0, 2.0, 3.0])
    e = _two_joints([5.0, 0.4, 0.4, 0.4], [5.0, -0.2, -0.2, -0.2])
    result = m.recovery_time(t, e, t_dist=1.0)
    assert result == 0.0
    assert isinstance(result, float)
    assert m.final_error(e) == pytest.approx(0.4)


def test_recovery_time_is_zero_at_default_t_dist_with_round_off():
    t = _log_1ms()
    e = _two_joints(np.where(t < T_DIST, 1.0, 0.0))
    assert m.recovery_time(t, e) == 0.0


def test_recovery_time_when_t_dist_falls_between_samples():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = _two_joints([1.0, 1.0, 0.0, 0.0, 0.0])
    # the first sample of [1.5, 4] is at 2, already recovered
    assert m.recovery_time(t, e, t_dist=1.5) == 0.5


def test_recovery_time_tol_is_a_keyword():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    e = _two_joints([0.0, 0.01, 0.0, 0.0])
    assert m.recovery_time(t, e, t_dist=1.0) == 1.0  # 0.01 > 1e-3
    assert m.recovery_time(t, e, t_dist=1.0, tol=0.02) == 0.0


def test_oscillations_count_sign_changes_beyond_tol_only():
    n_before = 5
    # joint 1 about its final value 0: kept samples are +0.01, +0.002, -0.01,
    # -0.02, +0.005 -> signs + + - - + -> 2 changes. The wiggles +-0.0005,
    # +0.0008 inside the band, and -0.001 (exactly at tol, not beyond) must not
    # count.
    d1 = [0.01, 0.0005, -0.0005, -0.001, 0.0008, 0.002, -0.01, -0.02, 0.005, 0.0005, 0.0]
    # joint 2 about its final value 0.3: -0.05, +0.04, -0.03, +0.002 -> 3 changes,
    # with a sample at exactly 0.3 (d = 0) between the last two
    d2 = [-0.05, 0.0009, 0.04, -0.0009, -0.03, 0.0, 0.002, 0.0, 0.0, 0.0, 0.0]
    # before t_dist: large alternations that are outside the window
    before = [1.0, -1.0, 1.0, -1.0, 1.0]
    e1 = np.array(before + d1)
    e2 = np.array(before + [0.3 + x for x in d2])
    t = np.arange(e1.size) * 0.1
    t_dist = t[n_before]
    result = m.oscillations(t, _two_joints(e1, e2), t_dist=t_dist)
    assert result == 5
    assert isinstance(result, int)
    assert m.oscillations(t, _two_joints(e1), t_dist=t_dist) == 2
    assert m.oscillations(t, _two_joints(np.zeros_like(e2), e2), t_dist=t_dist) == 3
    # a larger tol drops the +0.002 of both joints: 2 + 2
    assert m.oscillations(t, _two_joints(e1, e2), t_dist=t_dist, tol=0.003) == 4


def test_oscillations_include_the_sample_at_t_dist():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    # window [1, 3]: d = +0.1, -0.1, 0 -> 1 change only if the sample at t = 1 counts
    e = _two_joints([0.0, 0.1, -0.1, 0.0])
    assert m.oscillations(t, e, t_dist=1.0) == 1
    assert m.oscillations(t, e, t_dist=1.5) == 0


def test_monotone_decay_has_no_oscillation_damped_cosine_has():
    t = _log_1ms()
    s = np.clip(t - T_DIST, 0.0, None)
    decay = 0.1 * np.exp(-s / 0.1)
    assert m.oscillations(t, _two_joints(decay, -decay)) == 0
    # 0.1 sin(2 pi s / 0.2) exp(-s / 0.3) ends at a zero (s = 1.7 is 8.5 periods),
    # so d = e. Lobe k (s in [0.1 k, 0.1 (k + 1)]) has sign (-1)^k; it exceeds tol
    # for k <= 13 (value at its middle > tol) and stays within tol for k >= 14
    # (envelope at its start < tol): 14 lobes beyond tol -> 13 sign changes.
    ring = 0.1 * np.sin(2.0 * np.pi * s / 0.2) * np.exp(-s / 0.3)
    assert 0.1 * math.exp(-(0.1 * 13 + 0.05) / 0.3) > TOL > 0.1 * math.exp(-0.1 * 14 / 0.3)
    assert m.oscillations(t, _two_joints(ring)) == 13
    # with a tiny threshold all 17 lobes count
    assert m.oscillations(t, _two_joints(ring), tol=1e-12) == 16


def test_torque_variation_of_ramps():
    t = np.linspace(0.0, 2.0, 2001)
    tau = _two_joints(10.0 * t, -5.0 * t)  # total variations 20 and 10 N m over 2 s
    assert m.torque_variation(t, tau) == pytest.approx(15.0, rel=1e-12)


def test_torque_variation_of_chattering_torque():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    tau = _two_joints([1.0, -1.0, 1.0, -1.0, 1.0])  # |delta tau| = 2, four times
    assert m.torque_variation(t, tau) == 2.0


def test_torque_variation_duration_is_span_of_log():
    t = np.array([1.0, 2.0, 3.0])
    tau = _two_joints([0.0, 1.0, 2.0])
    assert m.torque_variation(t, tau) == 1.0  # 2 N m over t_end - t_0 = 2 s


def test_compute_metrics_on_a_hand_made_run():
    t = _log_1ms()
    q_d = _two_joints(np.sin(t), np.cos(t))
    k_dist = 2300
    e1 = np.full(t.size, 0.01)
    e1[k_dist : k_dist + 101] = 0.2  # pulse response on [2.3, 2.4]
    e1[k_dist + 101 :] = 0.0005  # settles to a small offset
    e = _two_joints(e1)
    q = q_d + e
    tau = _two_joints(5.0 * t, -t)
    result = m.compute_metrics(t, q, q_d, tau)

    assert tuple(result) == m.METRIC_NAMES
    assert m.METRIC_NAMES == (
        "rms_error",
        "max_error_motion",
        "peak_error_disturbance",
        "final_error",
        "recovery_time",
        "oscillations",
        "peak_torque",
        "torque_variation",
    )
    rms = math.sqrt((2300 * 0.01**2 + 101 * 0.2**2 + 1600 * 0.0005**2) / (2 * 4001))
    assert result["rms_error"] == pytest.approx(rms, rel=1e-9)
    assert result["max_error_motion"] == pytest.approx(0.01, rel=1e-9)
    assert result["peak_error_disturbance"] == pytest.approx(0.2, rel=1e-9)
    assert result["final_error"] == pytest.approx(0.0005, rel=1e-6)
    assert result["recovery_time"] == pytest.approx(0.101, abs=1e-9)
    assert result["oscillations"] == 0
    assert isinstance(result["oscillations"], int)
    assert result["peak_torque"] == pytest.approx(20.0, rel=1e-12)
    assert result["torque_variation"] == pytest.approx(6.0, rel=1e-9)  # (20 + 4) / 4


def test_compute_metrics_passes_t_dist_and_tol():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    q = _two_joints([0.0, 0.5, -0.05, 0.05, 0.0])
    q_d = np.zeros_like(q)
    tau = np.zeros_like(q)
    moved = m.compute_metrics(t, q, q_d, tau, t_dist=1.0, tol=0.01)
    assert moved["max_error_motion"] == 0.0
    assert moved["peak_error_disturbance"] == 0.5
    assert moved["recovery_time"] == 4.0 - 1.0  # |e| = 0.05 > tol at t = 3
    assert moved["oscillations"] == 2
    wide = m.compute_metrics(t, q, q_d, tau, t_dist=1.0, tol=0.1)
    assert wide["recovery_time"] == 1.0
    assert wide["oscillations"] == 0


@pytest.mark.parametrize(
    ("t", "match"),
    [
        (np.zeros((2, 4)), "1-D"),
        (np.array([0.0]), "at least 2 samples"),
        (np.array([0.0, 1.0, 1.0, 2.0]), "strictly increasing"),
        (np.array([0.0, 2.0, 1.0, 3.0]), "strictly increasing"),
        (np.array([0.0, 1.0, np.nan, 3.0]), "finite"),
    ],
)
def test_bad_times_raise(t, match):
    e = np.zeros((2, 4))  # t is checked first
    with pytest.raises(ValueError, match=match):
        m.rms_error(t, e)
    with pytest.raises(ValueError, match=match):
        m.torque_variation(t, e)


@pytest.mark.parametrize(
    "func",
    [
        m.rms_error,
        m.max_error_motion,
        m.peak_error_disturbance,
        m.recovery_time,
        m.oscillations,
        m.torque_variation,
    ],
)
def test_signal_shape_must_match_times(func):
    with pytest.raises(ValueError, match="samples"):
        func(_T, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="2-D"):
        func(_T, np.zeros(4))
    with pytest.raises(ValueError, match="samples"):
        func(_T, np.zeros((4, 2)))  # transposed


def test_tracking_error_shapes_must_match():
    with pytest.raises(ValueError, match="shape"):
        m.tracking_error(np.zeros((2, 4)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="2-D"):
        m.tracking_error(np.zeros(4), np.zeros(4))


def test_single_sample_raises_where_no_times_are_given():
    with pytest.raises(ValueError, match="at least 2 samples"):
        m.final_error(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="at least 2 samples"):
        m.peak_torque(np.zeros((2, 1)))


def test_compute_metrics_checks_every_signal():
    ok = np.zeros((2, 4))
    for args, name in [
        ((_T, np.zeros((2, 3)), ok, ok), "q has"),
        ((_T, ok, np.zeros((2, 3)), ok), "q_desired has"),
        ((_T, ok, ok, np.zeros((2, 5))), "tau has"),
        ((_T, ok, np.zeros((3, 4)), ok), "shape"),
    ]:
        with pytest.raises(ValueError, match=name):
            m.compute_metrics(*args, t_dist=1.0)


@pytest.mark.parametrize("func", [m.peak_error_disturbance, m.recovery_time, m.oscillations])
def test_empty_disturbance_window_raises(func):
    with pytest.raises(ValueError, match="disturbance window"):
        func(_T, _E, t_dist=3.5)  # after t_end
    with pytest.raises(ValueError, match="disturbance window"):
        func(_T[:3], _E[:, :3])  # the log ends at 2 s, before the default 2.3 s
    func(_T, _E, t_dist=3.0)  # t_dist == t_end: one sample, not empty


def test_empty_motion_window_raises():
    with pytest.raises(ValueError, match="motion window"):
        m.max_error_motion(_T, _E, t_dist=0.0)
    with pytest.raises(ValueError, match="motion window"):
        m.max_error_motion(_T + 5.0, _E, t_dist=2.3)  # log starts after t_dist


def test_compute_metrics_raises_for_t_dist_after_t_end():
    with pytest.raises(ValueError, match="disturbance window"):
        m.compute_metrics(_T, _E, _E, _E, t_dist=10.0)


@pytest.mark.parametrize("tol", [-1e-3, math.nan, math.inf])
def test_bad_tol_raises(tol):
    with pytest.raises(ValueError, match="tol"):
        m.recovery_time(_T, _E, t_dist=1.0, tol=tol)
    with pytest.raises(ValueError, match="tol"):
        m.oscillations(_T, _E, t_dist=1.0, tol=tol)


@pytest.mark.parametrize("t_dist", [math.nan, math.inf])
def test_non_finite_t_dist_raises(t_dist):
    with pytest.raises(ValueError, match="t_dist"):
        m.peak_error_disturbance(_T, _E, t_dist=t_dist)
    with pytest.raises(ValueError, match="t_dist"):
        m.max_error_motion(_T, _E, t_dist=t_dist)


@pytest.mark.usefixtures("no_warnings")
def test_nan_after_t_dist_propagates_only_to_metrics_that_read_it():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = _two_joints([0.5, 0.25, 1.0, np.nan, 0.0])
    assert m.max_error_motion(t, e, t_dist=2.0) == 0.5
    assert math.isnan(m.peak_error_disturbance(t, e, t_dist=2.0))
    assert math.isnan(m.recovery_time(t, e, t_dist=2.0))
    assert math.isnan(m.oscillations(t, e, t_dist=2.0))
    assert math.isnan(m.rms_error(t, e))
    assert m.final_error(e) == 0.0  # the last sample is finite


@pytest.mark.usefixtures("no_warnings")
def test_diverged_run_gives_nan_metrics_without_crashing():
    t = _log_1ms()
    q_d = _two_joints(np.sin(t), np.cos(t))
    q = q_d + 0.01
    q[0, t > 3.0] = np.inf  # diverges after the disturbance
    q[1, t > 3.5] = np.nan
    q_d[0, -1] = np.inf  # inf - inf
    tau = _two_joints(np.ones(t.size), np.ones(t.size))
    tau[1, -10:] = -np.inf
    result = m.compute_metrics(t, q, q_d, tau)
    assert tuple(result) == m.METRIC_NAMES
    assert result["max_error_motion"] == pytest.approx(0.01, rel=1e-9)
    for name in m.METRIC_NAMES:
        if name != "max_error_motion":
            assert math.isnan(result[name]), name


@pytest.mark.usefixtures("no_warnings")
def test_inf_error_gives_nan_not_inf():
    t = np.array([0.0, 1.0, 2.0])
    e = _two_joints([0.0, np.inf, 1.0])
    assert math.isnan(m.peak_error_disturbance(t, e, t_dist=0.5))
    assert math.isnan(m.rms_error(t, e))
    assert math.isnan(m.peak_torque(e))
    assert math.isnan(m.torque_variation(t, e))
    assert np.isnan(m.tracking_error(e, e)[0, 1])


def test_saturated_fraction_counts_the_samples_with_a_joint_at_its_limit():
    tau = np.array([[10.0, 20.0, -20.0, 5.0], [1.0, 2.0, 3.0, -8.0]])
    # joint 1 at its 20 N m limit at samples 1 and 2, joint 2 at its 8 N m at sample 3
    assert m.saturated_fraction(tau, [20.0, 8.0]) == pytest.approx(0.75)
    assert m.saturated_fraction(tau, [20.0, math.inf]) == pytest.approx(0.5)
    assert m.saturated_fraction(tau, [math.inf, math.inf]) == 0.0
    assert m.saturated_fraction(tau, [25.0, 9.0]) == 0.0
    # within round-off of the limit counts as at it
    assert m.saturated_fraction(tau * (1 - 1e-12), [20.0, 8.0]) == pytest.approx(0.75)
    assert math.isnan(m.saturated_fraction(np.array([[1.0, np.nan]]), [1.0]))
    with pytest.raises(ValueError, match="limit"):
        m.saturated_fraction(tau, [0.0, 1.0])


def test_torque_variation_ratio_is_against_the_reference():
    assert m.torque_variation_ratio(500.0, 125.0) == pytest.approx(4.0)
    for bad in ((math.nan, 1.0), (1.0, math.nan), (1.0, 0.0), (math.inf, 1.0)):
        assert math.isnan(m.torque_variation_ratio(*bad))
