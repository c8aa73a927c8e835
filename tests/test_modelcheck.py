"""The model check (limbtrack.modelcheck): a second filter weighing the sensors the other way,
and the std widened by the disagreement the sensor noise does not explain.

Its pieces against hand-made inputs (the tangent difference against Pinocchio, the excess
over the expected variance, chunks that continue each other), then the whole: a simulated
IMU that turns slowly on the skin (a model error the innovations cannot show) gets a wider
std, a clean simulation keeps its own, the estimates never change, and the CLI says what
the check did.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT

from limbtrack.errors import LimbtrackError
from limbtrack.fit import FitAccumulator
from limbtrack.io import read_estimates_csv
from limbtrack.kinematics import CompiledModel
from limbtrack.limb import ImuSite, Limb
from limbtrack.modelcheck import CHECK_EXCESS, CHECK_TIME, ModelCheck, check_noise
from limbtrack.simulate import imu_readings, random_trajectory
from limbtrack.tracker import FilterSettings, SensorNoise, Tracker


def _random_quat_xyzw(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_the_difference_is_pinocchios_on_rotations_and_wraps_hinges():
    limb = Limb("ring_chain", imus={f"seg{k}": ImuSite(f"imu{k}") for k in range(1, 6)})
    c = CompiledModel(limb).chain
    rng = np.random.default_rng(3)
    q0, q1 = np.zeros((4, limb.nq)), np.zeros((4, limb.nq))
    for j in limb.joints:
        for q in (q0, q1):
            for k in range(len(q)):
                if j.is_rotation:
                    q[k, j.idx_q : j.idx_q + 4] = _random_quat_xyzw(rng)
                else:
                    q[k, j.idx_q] = rng.uniform(-3.0, 3.0)
    q1[0, limb.joints[2].idx_q] = q0[0, limb.joints[2].idx_q] + 2 * math.pi + 0.1  # a turn on
    check = ModelCheck(c.kind, c.iq, c.iv, limb.nv)
    d = np.empty((4, limb.nv))
    from limbtrack.modelcheck import _tangent_differences

    _tangent_differences(c.kind, c.iq, c.iv, q0, q1, d)
    for k in range(4):
        for j in limb.joints:
            got = d[k, j.idx_v : j.idx_v + j.nv]
            if j.is_rotation:
                R0 = pin.Quaternion(q0[k, j.idx_q + 3], *q0[k, j.idx_q : j.idx_q + 3]).matrix()
                R1 = pin.Quaternion(q1[k, j.idx_q + 3], *q1[k, j.idx_q : j.idx_q + 3]).matrix()
                np.testing.assert_allclose(got, pin.log3(R0.T @ R1), atol=1e-9)
            else:
                want = math.remainder(q1[k, j.idx_q] - q0[k, j.idx_q], 2 * math.pi)
                assert got[0] == pytest.approx(want, abs=1e-12)
                assert -math.pi <= got[0] < math.pi
    assert d[0, limb.joints[2].idx_v] == pytest.approx(0.1, abs=1e-12)
    assert check.nv == limb.nv


def _hinge_check() -> ModelCheck:
    kind, iq, iv = np.array([-1, 0]), np.array([0, 0]), np.array([0, 0])
    return ModelCheck(kind, iq, iv, 1)


def test_only_the_excess_over_the_expected_difference_is_added():
    time = np.arange(0.0, 30.0, 0.01)
    n = len(time)
    var, var_check = np.full((n, 1), 1e-4), np.full((n, 1), 2e-4)
    # consistent: a difference of the size the two variances predict adds nothing
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, 1e-2, (n, 1)) * 0.3  # well inside sqrt(|2e-4 - 1e-4|) = 1e-2
    added = _hinge_check().added_variance(time, np.zeros((n, 1)), var, d, var_check)
    assert np.all(added == 0.0)
    # a steady 0.1 rad disagreement: its square, less CHECK_EXCESS times the expected one,
    # after a few CHECK_TIMEs
    steady = np.full((n, 1), 0.1)
    added = _hinge_check().added_variance(time, np.zeros((n, 1)), var, steady, var_check)
    settled = time > 5 * CHECK_TIME
    np.testing.assert_allclose(added[settled, 0], 0.01 - CHECK_EXCESS * 1e-4, rtol=1e-3)
    assert np.all(np.diff(added[:, 0]) >= -1e-15)  # it grows into it, no jump
    # chunks continue each other: two halves give what the whole gives
    check = _hinge_check()
    half = n // 2
    d = np.where(time[:, None] > 10.0, 0.1, 0.0)
    parts = [
        check.added_variance(time[s], np.zeros((len(time[s]), 1)), var[s], d[s], var_check[s])
        for s in (slice(0, half), slice(half, n))
    ]
    whole = _hinge_check().added_variance(time, np.zeros((n, 1)), var, d, var_check)
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-15)
    # rows with a non-finite value leave the running means as they were
    d_nan = d.copy()
    d_nan[1000:1100] = np.nan
    with_nan = _hinge_check().added_variance(time, np.zeros((n, 1)), var, d_nan, var_check)
    assert np.all(np.isfinite(with_nan))


def test_check_noise_leans_the_other_way():
    noise = check_noise(SensorNoise(gyro=0.03, accel=0.3, gyro_rest=0.004))
    assert noise.gyro == pytest.approx(0.015) and noise.accel == pytest.approx(3.0)
    assert noise.gyro_rest == 0.004
    # a tracker that leans on the gyro already (the fixed root's default) gets the reverse
    lean = check_noise(SensorNoise(gyro=0.03, accel=2.0))
    assert lean.gyro == pytest.approx(0.06) and lean.accel == pytest.approx(0.2)


def _wobbling(limb: Limb, seed: int, amplitude_deg: float):
    """The elbow's wrist IMU turning slowly on the skin: phi(t) = A sin(2 pi 0.1 t) about a
    fixed axis of the IMU (the gyro reads the wobble's rate too)."""
    truth = random_trajectory(limb, 20.0, 100.0, seed=seed)
    rec = imu_readings(limb, truth, SensorNoise(0.03, 0.3), seed=100 + seed)
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    w = 2 * math.pi * 0.1
    phi = math.radians(amplitude_deg) * np.sin(w * rec.time)
    rate = math.radians(amplitude_deg) * w * np.cos(w * rec.time)
    for k in range(len(rec.time)):
        R = pin.exp3(phi[k] * axis)  # the IMU's axes in the ones the model has
        rec.gyro[k, 0] = R.T @ rec.gyro[k, 0] + rate[k] * axis
        rec.accel[k, 0] = R.T @ rec.accel[k, 0]
    return rec, truth


@pytest.mark.parametrize("seed", [0, 1])
def test_a_slow_model_error_widens_the_std_and_leaves_the_estimates(elbow, seed):
    rec, truth = _wobbling(elbow, seed, 6.0)
    start = dict(zip(elbow.joint_names, truth.q[0]))
    plain = Tracker(elbow, FilterSettings(model_check=False), start).track(rec)
    checked = Tracker(elbow, FilterSettings(), start).track(rec)
    np.testing.assert_array_equal(checked.q, plain.q)  # only the std changes
    assert plain.model_std is None and checked.model_std is not None
    err = np.abs(checked.angle - truth.q)[200:]
    inside_plain = np.mean(err < 2 * plain.q_std[200:], axis=0)
    inside = np.mean(err < 2 * checked.q_std[200:], axis=0)
    # measured (seeds 0, 1): forearm 20 % and 1 % -> 72 % and 89 % within 2 std
    print(f"seed {seed}: within 2 std {inside_plain.round(2)} -> {inside.round(2)}")
    assert inside[1] > inside_plain[1] + 0.2
    assert np.all(inside >= inside_plain)
    np.testing.assert_allclose(checked.q_std**2, plain.q_std**2 + checked.model_std**2)
    fit = FitAccumulator(rec.imu_names)
    fit.add(checked, np.full(len(rec.time), 6))
    assert "forearm_pronation" in fit.summary().widened()


def test_a_clean_simulation_keeps_its_own_std(elbow, elbow_recording):
    rec, truth = elbow_recording
    start = dict(zip(elbow.joint_names, truth.q[0]))
    settings = FilterSettings(noise=SensorNoise(0.01, 0.05))
    plain = Tracker(elbow, FilterSettings(noise=settings.noise, model_check=False), start)
    est = Tracker(elbow, settings, start).track(rec)
    base = plain.track(rec)
    share = np.mean(est.model_std**2, axis=0) / np.mean(base.q_std**2, axis=0)
    assert np.all(share < 0.05), share  # measured 0-2 %
    fit = FitAccumulator(rec.imu_names)
    fit.add(est, np.full(len(rec.time), 6))
    summary = fit.summary()
    assert summary.widened() == []
    assert any("agrees within the sensor noise" in line for line in summary.lines())
    assert set(summary.model_check) == set(elbow.joint_names)


def test_a_check_filter_that_fails_is_said_and_the_run_goes_on(elbow, elbow_recording):
    rec, truth = elbow_recording
    tracker = Tracker(elbow, FilterSettings(), dict(zip(elbow.joint_names, truth.q[0])))
    first = tracker.process(rec.slice(0, 1000))
    assert first.model_std is not None

    def fail(*args, **kwargs):
        raise LimbtrackError("recording: the check diverged")

    tracker._check.process = fail  # type: ignore[union-attr]
    second = tracker.process(rec.slice(1000, len(rec)))
    assert second.model_std is None and np.all(np.isfinite(second.q_std))
    assert tracker.model_check_failed == (
        "the check filter stopped in rows 1001-2001: recording: the check diverged"
    )
    tracker.reset()
    assert tracker.model_check_failed is None
    assert tracker.process(rec.slice(0, 500)).model_std is not None


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "limbtrack", *map(str, args)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_the_cli_reports_the_check_and_can_skip_it(elbow, tmp_path):
    rec, _ = _wobbling(elbow, 0, 6.0)
    rec.to_csv(tmp_path / "rec.csv")
    common = ["--urdf", ROOT / "urdf" / "elbow_forearm.urdf", "--imu", "wrist=wrist_imu"]
    # the std here is the filter's and the check's alone
    common += ["--no-calibrate-mounting", "--no-smooth"]
    res = _run("track", tmp_path / "rec.csv", *common, "--out", tmp_path / "a.csv")
    assert res.returncode == 0, res.stderr
    assert (
        "  model check: a second filter weighing the sensors the other way disagrees" in res.stdout
    )
    fit = json.loads((tmp_path / "a.fit.json").read_text())
    assert fit["settings_used"]["model_check"] == "on"
    joint = fit["model_check"]["forearm_pronation"]
    assert joint["unit"] == "deg" and joint["added_std_rms"] > 0.1
    assert joint["added_std_max"] >= joint["added_std_rms"]
    res = _run(
        "track", tmp_path / "rec.csv", *common, "--no-model-check", "--out", tmp_path / "b.csv"
    )
    assert res.returncode == 0, res.stderr
    assert "model check" not in res.stdout
    fit = json.loads((tmp_path / "b.fit.json").read_text())
    assert fit["settings_used"]["model_check"] == "off" and fit["model_check"] == {}
    a, b = read_estimates_csv(tmp_path / "a.csv"), read_estimates_csv(tmp_path / "b.csv")
    np.testing.assert_array_equal(a["forearm_pronation"], b["forearm_pronation"])
    assert np.mean(a["forearm_pronation_std"]) > 1.5 * np.mean(b["forearm_pronation_std"])


def test_a_check_filter_that_keeps_restarting_stops_and_says_why(elbow, elbow_recording):
    rec, truth = elbow_recording
    tracker = Tracker(elbow, FilterSettings(), dict(zip(elbow.joint_names, truth.q[0])))
    tracker.process(rec.slice(0, 1000))
    assert tracker._check.restart_budget == 10  # the default budget of the check's filter
    tracker._check.restart_budget = 0
    rest = rec.slice(1000, len(rec))
    rest.time = rest.time + 1.0  # a 1 s gap: both filters restart after it
    est = tracker.process(rest)
    assert len(tracker.restarts) == 1 and est.model_std is None
    assert tracker.model_check_failed == (
        "the check filter stopped in rows 1001-2001: 1 restarts by row 1001, more than its "
        "budget of 0: it cannot follow these readings"
    )
