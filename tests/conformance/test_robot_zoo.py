"""Every robot of example-robot-data through the bridge, against numeric Pinocchio.

For each robot (a seeded subset in ``make test``, all of them with ``CROCAS_CONFORMANCE=full``, i.e.
``make conformance``), at a random configuration over the joint ranges: ABA, RNEA, the
configuration Lie groups and a frame placement equal Pinocchio's; a robot whose joint-space inertia
is singular (joints that carry no mass) is refused by ``FreeFwdDynamics`` exactly when Pinocchio's
CRBA is singular at the neutral configuration.
"""

from __future__ import annotations

import os

import example_robot_data as erd
import numpy as np
import pinocchio as pin
import pytest

from crocas import models

#: example-robot-data's own loader fails for these with the pinned pin (not crocas').
ERD_CANNOT_LOAD = {"cassie": "example-robot-data builds its SDF model only with pinocchio >= 3 bindings it lacks"}
ALL = sorted(set(erd.ROBOTS) - set(ERD_CANNOT_LOAD))
SUBSET = ["anymal", "bravo7_gripper", "double_pendulum_continuous", "hector", "icub_reduced", "kinova", "romeo",
          "solo12", "talos_full", "tiago", "ur5", "xarm7"]
ROBOTS = ALL if os.environ.get("CROCAS_CONFORMANCE") == "full" else [r for r in SUBSET if r in ALL]


def random_configuration(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(model.lowerPositionLimit) & (np.abs(model.lowerPositionLimit) < 1e3), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit) & (np.abs(model.upperPositionLimit) < 1e3), model.upperPositionLimit, np.pi)
    return pin.randomConfiguration(model, lo, hi)


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_matches_numeric_pinocchio(name):
    robot = models.load(name)
    m, d = robot.model, robot.model.createData()
    rng = np.random.default_rng(sum(map(ord, name)))
    q, v, tau, a = random_configuration(m, rng), rng.standard_normal(m.nv), rng.standard_normal(m.nv), rng.standard_normal(m.nv)
    arr = lambda z: np.asarray(z, dtype=float).ravel()  # noqa: E731

    np.testing.assert_allclose(arr(robot.rnea(q, v, a)), pin.rnea(m, d, q, v, a), rtol=1e-9, atol=1e-9)
    dq = 0.3 * rng.standard_normal(m.nv)
    q1 = pin.integrate(m, q, dq)
    np.testing.assert_allclose(arr(robot.integrate(q, dq)), q1, atol=1e-12)
    np.testing.assert_allclose(arr(robot.difference(q, q1)), pin.difference(m, q, q1), atol=1e-9)
    frame = m.frames[-1].name
    pin.framesForwardKinematics(m, d, q)
    p, R = robot.frame_placement(frame)(q)
    np.testing.assert_allclose(arr(p), d.oMf[m.getFrameId(frame)].translation, atol=1e-10)
    np.testing.assert_allclose(np.asarray(R), d.oMf[m.getFrameId(frame)].rotation, atol=1e-10)

    M = pin.crba(m, d, pin.neutral(m))                     # where the declaration checks it
    M = np.triu(M) + np.triu(M, 1).T
    singular = np.linalg.eigvalsh(M)[0] <= 1e-12 * max(1.0, np.abs(np.diag(M)).max())
    if singular:
        with pytest.raises(ValueError, match="singular joint-space inertia"):
            models.FreeFwdDynamics(robot)
        return
    models.FreeFwdDynamics(robot)
    acc = pin.aba(m, d, q, v, tau)
    np.testing.assert_allclose(arr(robot.aba(q, v, tau)), acc, rtol=1e-7, atol=1e-7 * max(1.0, np.abs(acc).max()))
