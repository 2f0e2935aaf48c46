"""The disturbance observer of the model-based laws (arns_pin.control.disturbance_observer).

- on the sliding dynamics ``rdot = -K r + delta / M - correction`` a step ``delta`` gives the
  closed form ``r(t) = delta / M (exp(-L t) - exp(-K t)) / (K - L)`` of the module's Eq. 3;
- the correction is ``L r + L K int r`` by hand, its integral clipped at the limit;
- on the spatial arm with a 2-6 mN m friction bias on every joint, ``ct`` with the observer
  holds every joint within 5 mrad RMS, and leaves less than without it.
"""

from __future__ import annotations

import numpy as np

from arns_pin.control.disturbance_observer import DisturbanceObserver
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import Scenario


def test_step_disturbance_response_is_the_closed_form_of_eq_3():
    K, L, M, delta, dt = np.array([5.0]), np.array([2.0]), 0.01, 0.003, 1e-5
    observer = DisturbanceObserver(bandwidth=L, limit=1e6)
    r = np.zeros(1)
    times = np.arange(0, 3.0, dt)
    rs = np.empty(times.size)
    for i in range(times.size):
        rs[i] = r[0]
        correction = observer.correction(r, K, dt)
        r = r + dt * (-K * r + delta / M - correction)
    exact = delta / M * (np.exp(-L[0] * times) - np.exp(-K[0] * times)) / (K[0] - L[0])
    assert np.abs(rs - exact).max() < 1e-3 * np.abs(exact).max()
    assert abs(rs[-1]) < 0.01 * np.abs(exact).max()  # the constant disturbance is rejected


def test_correction_by_hand_and_its_clipped_integral():
    observer = DisturbanceObserver(bandwidth=np.array([3.0, 4.0]), limit=2.0)
    K = np.array([10.0, 1.0])
    r1, r2 = np.array([0.1, -0.2]), np.array([0.3, 0.5])
    np.testing.assert_allclose(observer.correction(r1, K, 0.01), [0.3, -0.8])
    # L r2 + L K (r1 dt)
    np.testing.assert_allclose(observer.correction(r2, K, 0.01),
                               [0.9 + 30.0 * 0.001, 2.0 + 4.0 * -0.002])
    for _ in range(10000):
        observer.correction(np.array([1.0, 1.0]), K, 0.01)
    np.testing.assert_allclose(observer._integral, 2.0 / (np.array([3.0, 4.0]) * K))


def test_ct_with_the_observer_holds_the_spatial_arm_within_5_mrad():
    scenario = Scenario.load("spatial_6dof").replace(**{
        "disturbance.bias": [0.002, 0.003, 0.004, 0.005, 0.006, 0.004],
        "disturbance.scale": 0.0})
    rms = {}
    for on in (False, True):
        case = scenario.replace(**{"controller.disturbance_observer": on})
        result = run_variant(RunSpec(case, "ct", "arns_inertial+ct", 1, duration=1.5))
        rms[on] = np.array(result.meta["loop_metrics"]["tracking_rms_rad"])
    assert rms[True].max() <= 5e-3
    assert (rms[True] < rms[False]).all()
