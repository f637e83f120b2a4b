"""The gate-corner ESKF on hand-built flights: a still drone, a known circle, outliers,
camera latency (icarus.estimation; the cases in tests/estimation_cases.py)."""

from __future__ import annotations

import numpy as np
import pytest
from estimation_cases import (
    DT,
    circle_truth,
    frame_pixels,
    hover_truth,
    make_filter,
    ring_track,
    start_with_prior_error,
)

from icarus.camera import CameraConfig
from icarus.errors import IcarusUserError
from icarus.estimation import EstimatorConfig
from icarus.estimation.eskf import ERROR, STATE, difference, initial_state

CAMERA = CameraConfig()


def _truth_states(truth, k, n, accel_bias, gyro_bias):
    x = initial_state(np.tile(truth["position"][k], (n, 1)),
                      np.tile(truth["quaternion"][k], (n, 1)),
                      np.tile(truth["velocity"][k], (n, 1)))
    x[:, STATE["accel_bias"]], x[:, STATE["gyro_bias"]] = accel_bias, gyro_bias
    return x


def _fly(est, truth, track, steps, rng, accel_bias, gyro_bias, accel_noise, gyro_noise,
         gates_of, frame_every=2, record=None):
    """Propagate along ``truth`` with a noisy, biased IMU; a frame every ``frame_every``
    periods of the gates ``gates_of(k)`` (n, 2)."""
    n = est.x.shape[0]
    ids = np.arange(n)
    for k in range(1, steps + 1):
        f = truth["specific_force"] + accel_bias + rng.normal(0, accel_noise, (n, 3))
        w = truth["gyro"] + gyro_bias + rng.normal(0, gyro_noise, (n, 3))
        est.propagate(ids, f, w)
        if k % frame_every == 0:
            corners, uv, vis = frame_pixels(track, ids, gates_of(k),
                                            np.tile(truth["position"][k], (n, 1)),
                                            np.tile(truth["quaternion"][k], (n, 1)),
                                            CAMERA, rng)
            est.update(ids, corners, uv, vis)
        if record is not None:
            record(k, difference(_truth_states(truth, k, n, accel_bias, gyro_bias), est.x))


def _hover_case(n=8, seconds=10.0, seed=0):
    """A drone held still 4 m in front of a gate and 7 m from another, its IMU biased."""
    rng = np.random.default_rng(seed)
    steps = int(seconds / DT)
    truth = hover_truth(np.arange(steps + 1) * DT, position=(-4.0, 0.0, 1.5), yaw=0.0)
    track = ring_track(8, n, radius=6.0)
    # gates 0 and 1 of the ring moved in front of the drone, facing it
    track.centers[:, 0], track.centers[:, 1] = [0.0, 0.0, 2.0], [3.0, 1.5, 2.3]
    track.normals[:, :2], track.laterals[:, :2] = [1.0, 0, 0], [0.0, 1.0, 0]
    # the filter told its IMU's figures (0.05 m/s^2 and 0.005 rad/s a sample at 50 Hz)
    est = make_filter(n, EstimatorConfig(accel_noise_density=0.02, gyro_noise_density=0.002))
    start_with_prior_error(est, truth, rng)
    accel_bias = rng.normal(0, 0.15, (n, 3))
    gyro_bias = rng.normal(0, 0.015, (n, 3))
    gates = np.tile([[0, 1]], (n, 1))
    _fly(est, truth, track, steps, rng, accel_bias, gyro_bias, 0.05, 0.005,
         lambda k: gates)
    return est, truth, track, accel_bias, gyro_bias, rng


def test_still_drone_stays_put_and_learns_its_biases():
    est, truth, _, accel_bias, gyro_bias, _ = _hover_case()
    ids = np.arange(est.x.shape[0])
    position_error = np.linalg.norm(est.position(ids) - truth["position"][-1], axis=1)
    assert position_error.max() < 0.03, position_error
    assert np.linalg.norm(est.velocity(ids), axis=1).max() < 0.04
    # the biases drawn at 0.15 m/s^2 and 0.015 rad/s are found to a tenth of that
    assert np.abs(est.accel_bias(ids) - accel_bias).max() < 0.015
    assert np.abs(est.gyro_bias(ids) - gyro_bias).max() < 0.0015


def test_known_circle_is_tracked_within_its_covariance():
    """40 drones (a Monte Carlo batch) circle at 6 m/s past a ring of gates; the filter is
    told the true noise figures, so its normalized estimation error squared (NEES) of
    position and attitude should average the 6 degrees of freedom."""
    n, steps, sa, sg = 40, 300, 0.05, 0.005
    rng = np.random.default_rng(1)
    config = EstimatorConfig(accel_noise_density=sa * np.sqrt(DT),
                             gyro_noise_density=sg * np.sqrt(DT), accel_bias_walk=1e-5,
                             gyro_bias_walk=1e-6, pixel_sigma=1.0)
    est = make_filter(n, config)
    truth = circle_truth(np.arange(steps + 1) * DT)
    track = ring_track(8, n)
    start_with_prior_error(est, truth, rng)
    pick = np.r_[ERROR["position"], ERROR["attitude"]]
    nees, position_error = [], []

    def record(k, err):
        cov = est.P[:, pick][:, :, pick]
        e = err[:, pick]
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov), e).mean())
        position_error.append(np.linalg.norm(err[:, ERROR["position"]], axis=1).mean())

    def gates_of(k):
        ahead = (int(truth["angle"][k] // (2 * np.pi / 8)) + 1) % 8
        return np.tile([[ahead, (ahead + 1) % 8]], (n, 1))

    _fly(est, truth, track, steps, rng, rng.normal(0, config.init_accel_bias_sigma, (n, 3)),
         rng.normal(0, config.init_gyro_bias_sigma, (n, 3)), sa, sg, gates_of,
         record=record)
    mean_nees = float(np.mean(nees[50:]))
    # chi-square with 6 dof averaged over 40 runs and 250 steps: 6, within a factor 2
    assert 3.0 < mean_nees < 12.0, mean_nees
    assert float(np.mean(position_error[50:])) < 0.03


def _converged_hover(n=4):
    est, truth, track, _, _, rng = _hover_case(n=n, seconds=4.0, seed=3)
    corners, uv, vis = frame_pixels(track, np.arange(n), np.tile([[0, 1]], (n, 1)),
                                    np.tile(truth["position"][-1], (n, 1)),
                                    np.tile(truth["quaternion"][-1], (n, 1)), CAMERA, rng)
    return est, truth, track, corners, uv, vis


def _after(est, corners, uv, vis):
    x0, P0 = est.x.copy(), est.P.copy()
    weights = est.update(np.arange(est.x.shape[0]), corners, uv, vis)
    moved = est.x.copy()
    est.x[:], est.P[:] = x0, P0
    return moved, weights


@pytest.mark.parametrize("kernel", ["cauchy", "huber"])
def test_wrong_gate_and_wild_corner_do_not_pull_the_estimate(kernel):
    est, truth, track, corners, uv, vis = _converged_hover()
    est.config = est.config.model_copy(update={"robust_kernel": kernel})
    clean, _ = _after(est, corners, uv, vis)
    # the next gate's pixels reported as the active gate's (a detector's mix-up)
    wrong, wrong_vis = uv.copy(), vis.copy()
    wrong[:, :4], wrong_vis[:, :4] = uv[:, 4:], vis[:, 4:]
    assert wrong_vis[:, :4].all() and vis[:, :4].all()
    got, weights = _after(est, corners, wrong, wrong_vis)
    # a wild detection: one corner 150 px off
    wild = uv.copy()
    wild[:, 1] += [150.0, -120.0]
    got_wild, w_wild = _after(est, corners, wild, vis)
    p = STATE["position"]
    for moved in (got, got_wild):
        assert np.linalg.norm(moved[:, p] - clean[:, p], axis=1).max() < 0.02
    assert weights[:, :4].max() < 0.2 and w_wild[:, 1].max() < 0.2
    # without the kernel (no reweighting, no gate) the same corners pull it away
    est.config = est.config.model_copy(update={"robust_kernel": "huber", "kernel_scale": 1e6,
                                               "outlier_gate": 1e9})
    naive, _ = _after(est, corners, wrong, wrong_vis)
    assert np.linalg.norm(naive[:, p] - clean[:, p], axis=1).min() > 0.1


def test_a_delayed_frame_agrees_with_an_immediate_one():
    """A frame captured at period k and arriving 3 periods later, applied at its capture
    time, leaves the filter where applying it at once would have."""
    n, delay = 4, 3
    rng = np.random.default_rng(5)
    steps = 60
    truth = circle_truth(np.arange(steps + 1) * DT)
    track = ring_track(8, n)
    at_once, delayed, naive = (make_filter(n, history=delay + 1) for _ in range(3))
    for est in (at_once, delayed, naive):
        start_with_prior_error(est, truth, np.random.default_rng(2))
    ids = np.arange(n)
    capture = 40
    gates = np.tile([[1, 2]], (n, 1))
    frame = frame_pixels(track, ids, gates, np.tile(truth["position"][capture], (n, 1)),
                         np.tile(truth["quaternion"][capture], (n, 1)), CAMERA, rng)
    imu = [(truth["specific_force"] + rng.normal(0, 0.05, (n, 3)),
            truth["gyro"] + rng.normal(0, 0.005, (n, 3))) for _ in range(steps)]
    for k in range(1, capture + delay + 1):
        for est in (at_once, delayed, naive):
            est.propagate(ids, *imu[k - 1])
        if k == capture:
            at_once.update(ids, *frame)
        if k == capture + delay:
            delayed.update(ids, *frame, age=delay)
            naive.update(ids, *frame)  # as if captured now
    np.testing.assert_allclose(delayed.x, at_once.x, atol=1e-9)
    np.testing.assert_allclose(delayed.P, at_once.P, atol=1e-12)
    p = STATE["position"]
    assert np.linalg.norm(naive.x[:, p] - at_once.x[:, p], axis=1).min() > 0.1 * (
        np.linalg.norm(at_once.x[:, p] - delayed.x[:, p], axis=1).max() + 0.01)
    # a frame older than the history is dropped, not applied at the wrong time
    before = delayed.x.copy()
    delayed.update(ids, *frame, age=delay + 1)
    np.testing.assert_array_equal(delayed.x, before)
    assert delayed.dropped_frames == n


def test_estimator_config_is_closed_and_documented():
    with pytest.raises(Exception, match="pixel_sigmaa"):
        EstimatorConfig.model_validate({"pixel_sigmaa": 1.0})
    for name, field in EstimatorConfig.model_fields.items():
        assert field.description, name
    assert IcarusUserError  # the env config turns validation errors into one-liners
