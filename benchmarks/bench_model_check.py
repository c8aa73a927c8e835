"""The model check on the real recordings: how often the truth lies within 2 std, without and
with it, and what it costs.

Each recording with ground truth in ../shared/data (or $LIMBTRACK_SHARED_DATA), tracked
with the defaults through the API, once with ``model_check=False`` and once with the
default check (:mod:`limbtrack.modelcheck`):

* OpenAXES UR5 circle-100 and circle-250, the documented workflow (nominal IMU sites, the
  starting pose stated, the mounting calibrated from the start and held); pan, lift
  (standing for lift + elbow) and wrist 1 against the encoders;
* the RING chain, rigid and foam-mounted IMUs, the three hinges after the first 5 s
  against the optical truth.

Printed per joint: RMSE [deg] (the same both ways: the check changes only the std), mean
reported std [deg] and the share of rows whose error is within 2 std, and the wall time of
each run. Recordings that are absent are skipped, saying so.

    python benchmarks/bench_model_check.py        # ~1 min
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from limbtrack import FilterSettings, Tracker
from limbtrack.datasets import START_POSE, default_data_root, load_openaxes, openaxes_limb
from limbtrack.limb import ImuSite, Limb
from limbtrack.ring import load_ring

SKIP_S = 5.0  # RING: the first seconds settle (as tests/test_ring.py)


def _wrapped(angle: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * angle))


def _row(label: str, name: str, err: np.ndarray, std_off: np.ndarray, std_on: np.ndarray):
    rmse = np.degrees(np.sqrt(np.mean(err**2)))
    inside_off = 100 * np.mean(np.abs(err) < 2 * std_off)
    inside_on = 100 * np.mean(np.abs(err) < 2 * std_on)
    print(
        f"{label:<20}{name:<22}{rmse:>8.2f}{np.degrees(std_off.mean()):>10.2f}"
        f"{np.degrees(std_on.mean()):>10.2f}{inside_off:>9.0f} %{inside_on:>7.0f} %"
    )


def _both(limb: Limb, recording, initial_pose=None):
    out, seconds = [], []
    for check in (False, True):
        t0 = time.perf_counter()
        tracker = Tracker(limb, FilterSettings(model_check=check), initial_pose)
        out.append(tracker.track(recording))
        seconds.append(time.perf_counter() - t0)
    return out, seconds


def main() -> int:
    warnings.filterwarnings("ignore")
    root = default_data_root()
    print(f"{'recording':<20}{'joint':<22}{'RMSE':>8}{'std off':>10}{'std on':>10}"
          f"{'2 std off':>11}{'on':>9}")  # fmt: skip
    for trial_name in ("circle-100", "circle-250"):
        try:
            trial = load_openaxes(root, trial_name)
        except Exception as e:  # noqa: BLE001 - a benchmark says why and goes on
            print(f"OpenAXES {trial_name}: skipped ({e})")
            continue
        limb = openaxes_limb("nominal")
        truth = trial.truth_for(limb)
        start = {j: START_POSE[j] for j in limb.joint_names}
        (off, on), sec = _both(limb, trial.scaled_recording(), start)
        for i, name in enumerate(limb.joint_names):
            err = on.angle[:, i] - truth[:, i]
            _row(f"OpenAXES {trial_name}", name, err, off.q_std[:, i], on.q_std[:, i])
        print(f"{'':<20}time {sec[0]:.1f} s without, {sec[1]:.1f} s with the check")
    for mounting in ("rigid", "nonrigid"):
        try:
            trial = load_ring(root, mounting=mounting)
        except Exception as e:  # noqa: BLE001
            print(f"RING {mounting}: skipped ({e})")
            continue
        rec = trial.recording
        limb = Limb("ring_chain", imus={f"seg{k}": ImuSite(f"imu{k}") for k in range(1, 6)})
        (off, on), sec = _both(limb, rec)
        for name, truth in trial.truth.items():
            col = next(j.idx_v for j in on.joints if j.name == name)
            err = _wrapped(on.joint(name) - truth)
            ok = (rec.time >= SKIP_S) & np.isfinite(err)
            _row(f"RING {mounting}", name, err[ok], off.q_std[ok, col], on.q_std[ok, col])
        print(f"{'':<20}time {sec[0]:.1f} s without, {sec[1]:.1f} s with the check")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
