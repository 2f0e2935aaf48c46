"""Load a scenario, run two planners, hold the estimated coupling against Pinocchio's truth, show.

Run it from anywhere: ``python examples/estimated_coupling.py [--duration S] [--html OUT.html]``.
The ARNS planners estimate the coupling ``L_g = H_w omega_b + H_wphi qdot`` online (``L_g``
about the CoM, world axes; ``omega_b`` in base axes); ``arns_inertial`` identifies the target's
inertial parameters, so its ``[H_w H_wphi]`` is a full estimate in Pinocchio's own frames.
"""

from __future__ import annotations

import argparse

import numpy as np

import arns_pin as ap

#: The estimate's relative Frobenius error against the truth at the end of the run must be
#: below this: the target is identified to about 1 % after a few seconds (README).
TOLERANCE = 0.05


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    parser.add_argument("--html", default=None, help="write the meshcat replay to this page")
    args = parser.parse_args(argv)

    scenario = ap.Scenario.load("paper_planar").replace(**{"sim.duration": args.duration})
    results = ap.run(scenario, variants=["rns_oracle", "arns_inertial"], jobs=2)
    print(results.metrics[["base_attitude_peak_rad", "H_error_rel_final"]].to_string())

    run = results["arns_inertial"]
    H_true, H_hat = run.H_true[-1], run.H_hat[-1]  # (3, 3 + n) [kg m^2], Pinocchio's frames
    error = float(np.linalg.norm(H_hat - H_true) / np.linalg.norm(H_true))
    with np.printoptions(precision=4, suppress=True):
        print("H true [kg m^2]\n", H_true, "\nH estimated [kg m^2]\n", H_hat)
    print(f"relative error of the estimated coupling: {error:.2e} (tolerance {TOLERANCE})")
    if args.html:
        print("replay:", ap.show(run).save(args.html))
    return 0 if error < TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
