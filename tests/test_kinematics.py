"""The compiled observation model against Pinocchio, for every joint kind (1e-9).

Pinocchio is the oracle: ``getFrameVelocity`` and ``getFrameClassicalAcceleration`` (LOCAL)
of each IMU frame, gravity rotated into the IMU's axes, at random states. The chains cover
revolute, continuous, prismatic and ball joints under a fixed, ball or floating root; the
manifold operations are held equal to ``pin.integrate`` / ``pin.difference``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from limbtrack.kinematics import CompiledModel
from limbtrack.limb import ImuSite, Limb
from limbtrack.measurement import MeasurementModel

EVERY_KIND = """<robot name="every_kind">
  <link name="world"/>
  <link name="trunk"/><link name="upper"/><link name="fore"/><link name="slide"/>
  <link name="hand"/>
  <joint name="root" type="floating"><parent link="world"/><child link="trunk"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.2 -0.1 0.4"/></joint>
  <joint name="shoulder" type="ball"><parent link="trunk"/><child link="upper"/>
    <origin xyz="0.05 0.2 0.4" rpy="0.3 0.1 -0.2"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 -0.3" rpy="0 0.2 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="telescope" type="prismatic"><parent link="fore"/><child link="slide"/>
    <origin xyz="0 0.02 -0.1" rpy="0.1 0 0"/><axis xyz="0 0.6 -0.8"/>
    <limit lower="-0.1" upper="0.1" effort="1" velocity="1"/></joint>
  <joint name="wrist" type="continuous"><parent link="slide"/><child link="hand"/>
    <origin xyz="0.01 0 -0.2" rpy="0 0 0.5"/><axis xyz="1 0 0"/></joint>
</robot>"""

IMUS = {
    "trunk": ImuSite("trunk", (0.1, 0.05, 0.2), (0.1, 0.2, 0.3)),
    "upper": ImuSite("upper", (0.02, 0.03, -0.15), (-0.3, 0.2, 1.0)),
    "fore": ImuSite("fore", (0.0, 0.03, -0.12), (0.5, 0.0, 0.0)),
    "hand": ImuSite("hand", (0.05, 0.01, -0.05), (0.0, -0.4, 0.2)),
}


def limbs() -> dict[str, Limb]:
    return {
        "floating": Limb(EVERY_KIND, IMUS),
        "ball_root": Limb(EVERY_KIND, IMUS, base="ball"),
        "fixed": Limb(EVERY_KIND, {k: v for k, v in IMUS.items() if k != "trunk"}, base="fixed"),
        "elbow_forearm": Limb("elbow_forearm", {"wrist": "wrist_imu"}),
        "arm_on_trunk": Limb(
            "arm", {"u": "upper_arm_imu", "w": "wrist_imu", "h": "hand_imu"}, base="floating"
        ),
    }


def random_state(limb: Limb, rng: np.random.Generator):
    q = limb.random_configuration(rng)
    v = rng.normal(0, 2.0, limb.nv)
    a = rng.normal(0, 5.0, limb.nv)
    base = rng.normal(0, 3.0, 3) if limb.floating else None
    return q, v, a, base


def pinocchio_readings(limb: Limb, q, v, a, base) -> np.ndarray:
    """The oracle: Pinocchio's frame velocity and classical acceleration, LOCAL."""
    model, data = limb.model, limb.model.createData()
    q_pin, v_pin, a_pin = limb.pinocchio_state(q, v, a, base)
    pin.forwardKinematics(model, data, q_pin, v_pin, a_pin)
    pin.updateFramePlacements(model, data)
    out = []
    for imu in limb.imus:
        omega = pin.getFrameVelocity(model, data, imu.frame_id, pin.LOCAL).angular
        acc = pin.getFrameClassicalAcceleration(model, data, imu.frame_id, pin.LOCAL).linear
        R = data.oMf[imu.frame_id].rotation
        out.append(np.concatenate([omega, acc - R.T @ limb.gravity_world]))
    return np.concatenate(out)


@pytest.mark.parametrize("name", list(limbs()))
def test_compiled_readings_equal_pinocchio(name):
    limb = limbs()[name]
    compiled, reference = CompiledModel(limb), MeasurementModel(limb)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        q, v, a, base = random_state(limb, rng)
        z_pin = pinocchio_readings(limb, q, v, a, base)
        worst = max(worst, np.abs(compiled(q, v, a, base) - z_pin).max())
        assert np.allclose(reference(q, v, a, base), z_pin, atol=1e-9, rtol=0)
    assert worst < 1e-9, f"{name}: compiled vs Pinocchio {worst:.2e}"


def test_every_kind_is_present():
    kinds = [j.kind for j in limbs()["floating"].joints]
    assert kinds == ["floating", "ball", "revolute", "prismatic", "continuous"]
    assert [j.kind for j in limbs()["ball_root"].joints][0] == "ball"
    assert [j.kind for j in limbs()["fixed"].joints][0] == "ball"


def test_floating_root_acceleration_enters_like_gravity():
    """A floating root accelerating at a reads as gravity g - a in every accelerometer."""
    limb = limbs()["floating"]
    h = CompiledModel(limb)
    rng = np.random.default_rng(3)
    q, v, a, _ = random_state(limb, rng)
    R_world_root = limb.T_world_imu(q)  # noqa: F841 (placements exercised)
    base = np.array([1.0, -2.0, 0.5])
    pin_model, data = limb.model, limb.model.createData()
    pin.framesForwardKinematics(pin_model, data, limb.configuration(q))
    R_wr = data.oMi[1].rotation
    z_moving = h(q, v, a, base)
    shifted = Limb(EVERY_KIND, IMUS, gravity=limb.gravity_world - R_wr @ base)
    assert np.allclose(z_moving, CompiledModel(shifted)(q, v, a, np.zeros(3)), atol=1e-12)


@pytest.mark.parametrize("name", ["floating", "fixed", "elbow_forearm"])
def test_the_motion_is_pinocchio_integrate(name):
    """A step of the motion and the step between two configurations are pin.integrate and
    pin.difference (rotations as quaternions, steps in the child's axes)."""
    limb = limbs()[name]
    rng = np.random.default_rng(5)
    for _ in range(50):
        q0 = limb.random_configuration(rng)
        d = rng.normal(0, 0.7, limb.nv)
        q1 = limb.integrate(q0, d)
        _, dv_pin, _ = limb.pinocchio_state(q0, d, np.zeros(limb.nv))
        ref = pin.integrate(limb.model, limb.configuration(q0), dv_pin)
        got = limb.configuration(q1)
        # a floating root: Pinocchio's SE(3) step also moves the position, which is not ours
        rot = slice(3, 7) if limb.floating else slice(0, 0)
        if limb.floating:
            assert np.allclose(got[rot], ref[rot], atol=1e-12) or np.allclose(
                got[rot], -ref[rot], atol=1e-12
            )
            assert np.allclose(got[7:], ref[7:], atol=1e-12)
        else:
            assert np.allclose(got, ref, atol=1e-12)
        assert np.allclose(limb.displacement(q0, q1), d, atol=1e-9)


@pytest.mark.parametrize("name", ["floating", "fixed", "elbow_forearm"])
def test_the_error_chart_turns_rotations_in_their_parents_axes(name):
    """q (+) d turns a rotation by exp(d) on the left (d in the parent's axes, the world's
    for a root), adds to 1-DoF angles, and q1 (-) q0 inverts it."""
    limb = limbs()[name]
    rng = np.random.default_rng(6)
    for _ in range(50):
        q0 = limb.random_configuration(rng)
        d = rng.normal(0, 0.7, limb.nv)
        q1 = limb.retract(q0, d)
        assert np.allclose(limb.difference(q0, q1), d, atol=1e-9)
        for j in limb.joints:
            if j.is_rotation:
                R0 = pin.Quaternion(q0[j.idx_q : j.idx_q + 4]).toRotationMatrix()
                R1 = pin.Quaternion(q1[j.idx_q : j.idx_q + 4]).toRotationMatrix()
                assert np.allclose(R1, pin.exp3(d[j.idx_v : j.idx_v + 3]) @ R0, atol=1e-12)
            else:
                assert q1[j.idx_q] == pytest.approx(q0[j.idx_q] + d[j.idx_v])
