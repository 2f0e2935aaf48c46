"""The nominal feedforward law ``pd_ff`` and ``ct_elm`` on it, against independent paths.

- ``pd_ff`` minus PD is ``tau_ref - M_ii qddot_d``, with ``tau_ref`` the joint torque that
  makes Pinocchio's free-floating ABA (no wrench on the base) return ``qddot_d``, solved from
  ABA's linearity in the torque, not from ``crba``;
- a ``ct_elm`` whose gate has seen no data is ``pd_ff`` (its gains start at 0);
- ``ct_elm``'s targets on the nominal plant with a known joint torque ``d`` equal the hand
  result ``(Mbar^-1 diag(M_ii) - 1) w + Mbar^-1 d`` (``w`` the feedback acceleration), with
  ``Mbar`` the Schur complement of ``pin.crba``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import arns_pin as ap
from arns_pin.control import JointReference, PDController
from arns_pin.control.adaptive_robust import OnlineGate
from arns_pin.control.computed_torque import FeedforwardELMController, FeedforwardPDController
from arns_pin.control.elm import ELM, InputNormalizer
from arns_pin.control.training import CONTROLLER_SPECS, feedforward_targets
from arns_pin.sim.closed_loop import joint_inertia_diagonal
from arns_pin.sim.plant import Plant

URDF = Path(__file__).resolve().parent.parent / "urdf"


@pytest.fixture(scope="module")
def robot():
    return ap.load_robot(URDF / "spatial_6dof.urdf")


def _random_state(robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = robot.configuration(rng.uniform(-1.5, 1.5, robot.n_joints))
    q[3:7] = pin.Quaternion(pin.exp3(rng.normal(size=3))).coeffs()
    return q, rng.normal(size=robot.nv)


def _torque_for(robot, q: np.ndarray, v: np.ndarray, qddot: np.ndarray) -> np.ndarray:
    """The joint torque [N m] whose free-floating ABA joint acceleration is ``qddot``."""
    model, data = robot.model, robot.model.createData()
    n = robot.n_joints

    def joint_acc(u: np.ndarray) -> np.ndarray:
        return pin.aba(model, data, q, v, np.concatenate([np.zeros(6), u]))[6:].copy()

    drift = joint_acc(np.zeros(n))
    mbar_inv = np.column_stack([joint_acc(np.eye(n)[i]) - drift for i in range(n)])
    return np.linalg.solve(mbar_inv, qddot - drift)


def _schur(robot, q: np.ndarray) -> np.ndarray:
    M = pin.crba(robot.model, robot.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    return M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:])


def test_pd_ff_adds_the_reference_torque_of_free_floating_aba_to_pd(robot):
    rng = np.random.default_rng(31)
    n = robot.n_joints
    K, Lam = rng.uniform(20, 80, n), rng.uniform(1, 2, n)
    law, pd = FeedforwardPDController(K, Lam, robot), PDController(K, Lam)
    data = robot.model.createData()
    for _ in range(4):
        q, v = _random_state(robot, rng)
        ref = JointReference(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n) * 3)
        joints, qdot = ref.q + 0.1 * rng.normal(size=n), v[6:]
        inertia = joint_inertia_diagonal(robot, data, q)
        law.observe(q, v)
        got = law.torque(joints, qdot, ref, inertia, 1e-3) - pd.torque(joints, qdot, ref,
                                                                      inertia, 1e-3)
        want = _torque_for(robot, q, v, ref.qddot) - inertia * ref.qddot
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def _elms(rng: np.random.Generator, n: int) -> list[ELM]:
    scale = np.array([0.5, 0.2, 0.5, 0.01, 0.05])
    normalizer = InputNormalizer(np.zeros(5), scale)
    return [ELM(rng.uniform(-1, 1, (20, 5)), rng.uniform(-1, 1, 20),
                rng.standard_normal(20), normalizer) for _ in range(n)]


def test_ct_elm_before_any_gate_evidence_is_pd_ff_and_then_departs(robot):
    rng = np.random.default_rng(32)
    n = robot.n_joints
    K, Lam = rng.uniform(20, 80, n), rng.uniform(1, 2, n)
    ff = FeedforwardPDController(K, Lam, robot)
    ct_elm = FeedforwardELMController(K, Lam, _elms(rng, n), robot, E_max=np.ones(n),
                                      gate=OnlineGate(K, Lam, time_constant=0.1),
                                      backend="python")
    assert CONTROLLER_SPECS["ct_elm"].identification_controller == "pd_ff"
    q, v = _random_state(robot, rng)
    ref = JointReference(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n))
    inertia = joint_inertia_diagonal(robot, robot.model.createData(), q)
    joints = ref.q + 0.05 * rng.normal(size=n)
    for law in (ff, ct_elm):
        law.observe(q, v)
    u_ff = ff.torque(joints, v[6:], ref, inertia, 1e-3)
    u_elm = ct_elm.torque(joints, v[6:], ref, inertia, 1e-3)
    np.testing.assert_allclose(u_elm, u_ff, rtol=0, atol=1e-12 * np.abs(u_ff).max())
    # The gate's gains open once it has data: the ELM and robust terms then change the torque.
    for k in range(200):
        v[6:] += 1e-3 * rng.normal(size=n)
        ct_elm.observe(q, v)
        u_elm = ct_elm.torque(joints, v[6:], ref, inertia, 1e-3)
    assert ct_elm.gate.gain.max() > 0.0


def test_ct_elm_targets_recover_a_known_disturbance(robot):
    n = robot.n_joints
    rng = np.random.default_rng(33)
    K, Lam = np.full(n, 20.0), np.full(n, 2.0)
    law = FeedforwardPDController(K, Lam, robot)
    plant = Plant(robot, robot.configuration(rng.uniform(-1, 1, n)), np.zeros(robot.nv))
    data = robot.model.createData()
    neutral = pin.neutral(robot.model)
    keys = ("t", "q", "v", "qddot", "u", "joints", "inertia", "q_d", "qdot_d", "qddot_d", "want")
    rows: dict[str, list] = {k: [] for k in keys}
    for k in range(60):
        t = 0.01 * k
        joints = pin.difference(robot.model, neutral, plant.q)[6:]
        amp, w = np.linspace(0.2, 0.4, n), np.linspace(1.0, 2.0, n)
        ref = JointReference(amp * np.sin(w * t), amp * w * np.cos(w * t),
                             -amp * w**2 * np.sin(w * t))
        inertia = joint_inertia_diagonal(robot, data, plant.q)
        law.observe(plant.q, plant.v)
        u = law.torque(joints, plant.v[6:], ref, inertia, 0.01)
        d = 0.3 * np.sin(np.arange(n) + 0.1 * k)  # known disturbance [N m]
        e, edot = joints - ref.q, plant.v[6:] - ref.qdot
        feedback = -Lam * edot - K * (edot + Lam * e)  # w = qddot_r - qddot_d - K r
        schur = _schur(robot, plant.q)
        want = np.linalg.solve(schur, inertia * feedback + d) - feedback
        for key, value in (("t", t), ("q", plant.q.copy()), ("v", plant.v.copy()), ("u", u),
                           ("joints", joints), ("inertia", inertia), ("q_d", ref.q),
                           ("qdot_d", ref.qdot), ("qddot_d", ref.qddot), ("want", want)):
            rows[key].append(value)
        plant.step(u + d, 0.01)
        rows["qddot"].append(plant.last_acceleration[6:].copy())
    arr = {key: np.array(value) for key, value in rows.items()}
    X, target = feedforward_targets(robot, arr["t"], arr["q"], arr["v"], arr["qddot"], arr["u"],
                                    arr["inertia"], arr["joints"], arr["q_d"], arr["qdot_d"],
                                    arr["qddot_d"])
    assert X.shape == (n, 60, 5)
    scale = np.abs(arr["want"]).max()
    assert scale > 0.1  # the case is not trivial: the disturbance and feedback act
    np.testing.assert_allclose(target.T, arr["want"], rtol=0, atol=1e-9 * scale)
