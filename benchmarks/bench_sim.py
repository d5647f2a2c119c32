"""Reference simulator speed: 3-unit robot, one point load (issue 4 targets).

    .venv/bin/python benchmarks/bench_sim.py

Prints the warm-started and cold medians of the numba shooting solver (tensions and joints
holds), the RK4 step-count convergence, and a plain SciPy implementation of the same
shooting problem (solve_ivp + least_squares, as a user would write it) at equal accuracy,
with the ratio measured in this one run.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from cathsense.robot import load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator

ROBOT = load_robot("article-3unit")
T = np.array([[3.0, 0.5, 1.0], [0.5, 2.5, 0.5], [1.5, 0.5, 4.0]])
Q = np.radians([[0.0, 30.0], [45.0, 20.0], [90.0, 40.0]])


def load(k: int = 0) -> tuple[PointLoad, ...]:
    return (PointLoad(2, 0.5, force=(0.0, 0.2 + 1e-3 * k, 0.05)),)


def median_ms(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for k in range(n):
        t = time.perf_counter()
        fn(k)
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def scipy_tensions(tensions: np.ndarray, ld: PointLoad, rtol: float) -> np.ndarray:
    """Same shooting problem, plain SciPy: RK45 per unit + least_squares on the base wrench."""
    sim = Simulator(ROBOT)
    kp = sim.kp
    from cathsense.sim.rod import rhs

    s_c = ROBOT.arc_start(ld.unit) + ld.sigma * ROBOT.lengths[ld.unit]
    edges = np.concatenate([[0.0], np.cumsum(ROBOT.lengths)])
    breaks = sorted({*edges.tolist(), s_c})
    obs = np.zeros((0, 12))

    def f(s: float, y: np.ndarray) -> np.ndarray:
        unit = min(int(np.searchsorted(edges, s, side="right")) - 1, ROBOT.n_units - 1)
        dy = np.empty(y.size)
        uv = np.array([0, 0, 0, 0, 0, 1.0])
        rhs(y, unit, kp.up[unit, 0:3], kp.up[unit, 3:6], kp.rm, tensions, kp.fd, obs, uv, dy,
            np.empty(3))  # fmt: skip
        return dy

    def shoot(x: np.ndarray) -> np.ndarray:
        y = np.zeros(18 + 3 * ROBOT.n_units)
        y[3] = y[7] = y[11] = 1.0
        y[12:15] = x[:3] * kp.sc[0]
        y[15:18] = x[3:] * kp.sc[0] * kp.sc[1]
        for a, b in itertools.pairwise(breaks):
            y = solve_ivp(f, (a, b), y, rtol=rtol, atol=rtol * 1e-3).y[:, -1]
            if abs(b - s_c) < 1e-15:
                y[12:15] -= ld.force
                y[15:18] -= ld.moment
        return np.concatenate([y[12:15] / kp.sc[0], y[15:18] / (kp.sc[0] * kp.sc[1])])

    sol = least_squares(shoot, np.zeros(6), xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return np.asarray(sol.x)


def main() -> None:
    sim = Simulator(ROBOT)
    sim.solve_tensions(T, load())  # compile / load the numba cache
    sim.solve_joints(Q, load())
    warm_t = median_ms(lambda k: sim.solve_tensions(T * (1 + 1e-3 * k), load(k)), 200)
    cold_t = median_ms(lambda k: sim.solve_tensions(T, load(k), warm=False), 50)
    warm_j = median_ms(lambda k: sim.solve_joints(Q + 1e-3 * k, load(k)), 200)
    cold_j = median_ms(lambda k: sim.solve_joints(Q, load(k), warm=False), 30)
    print("3-unit robot, one point load, RK4 24 steps/unit")
    print(f"  tensions hold: warm {warm_t:.3f} ms median, cold {cold_t:.3f} ms median")
    print(f"  joints hold:   warm {warm_j:.3f} ms median, cold {cold_j:.3f} ms median")
    print("  targets: warm <= 2 ms (aim 1 ms), cold <= 20 ms")
    disks = Simulator(ROBOT, SimOptions(tendon_path="disks"))
    disks.solve_joints(Q, load())
    warm_d = median_ms(lambda k: disks.solve_joints(Q + 1e-3 * k, load(k)), 100)
    cold_d = median_ms(lambda k: disks.solve_joints(Q, load(k), warm=False), 20)
    print(f"  joints hold, 20 disks/unit: warm {warm_d:.3f} ms, cold {cold_d:.3f} ms median")
    one = load_robot("article-1unit")
    print("discrete disks vs continuous tendon path, 1 unit, alpha = 0, joints hold:")
    for beta in (30.0, 60.0, 90.0):
        q1 = np.radians([[0.0, beta]])
        tc = Simulator(one).solve_joints(q1).tensions_N[0, 0]
        td = Simulator(one, SimOptions(tendon_path="disks")).solve_joints(q1).tensions_N[0, 0]
        print(f"  beta {beta:4.0f} deg: driving cable {tc:.4f} N continuous, {td:.4f} N with "
              f"{one.units[0].disks} disks ({100 * (td - tc) / tc:+.3f} %)")  # fmt: skip

    ref = Simulator(ROBOT, SimOptions(steps_per_unit=400)).solve_tensions(T, load())
    print("RK4 convergence (tip error vs 400 steps/unit):")
    for n in (8, 12, 16, 24, 32, 48):
        tip = (
            Simulator(ROBOT, SimOptions(steps_per_unit=n)).solve_tensions(T, load()).tip_position_m
        )
        print(f"  {n:3d} steps/unit: {np.linalg.norm(tip - ref.tip_position_m):.2e} m")

    # SciPy at equal accuracy: tighten rtol until its base wrench agrees with ours to the
    # accuracy our 24-step solution has against the 400-step reference.
    ours = Simulator(ROBOT).solve_tensions(T, load())
    target = np.linalg.norm(ours.tip_position_m - ref.tip_position_m)
    ld = load()[0]
    for rtol in (1e-6, 1e-8, 1e-10):
        t0 = time.perf_counter()
        x = scipy_tensions(T, ld, rtol)
        dt = 1e3 * (time.perf_counter() - t0)
        sim_check = Simulator(ROBOT, SimOptions(steps_per_unit=400))
        prob = sim_check._problem(0, load(), (), Tg=T)
        Y = sim_check.states(prob)
        f, _ = sim_check.kernel_funcs(prob, Y)
        f(x)
        err = float(np.linalg.norm(Y[-1, 0:3] - ref.tip_position_m))
        print(f"  scipy rtol {rtol:.0e}: {dt:8.1f} ms, tip error {err:.2e} m")
        if err <= max(float(target), 1e-12) * 1.5:
            break
    print(f"scipy solve_ivp+least_squares (cold) / ours cold: {dt / cold_t:.0f}x")
    print(f"scipy (cold) / ours warm: {dt / warm_t:.0f}x  (our tip error {target:.2e} m)")


if __name__ == "__main__":
    main()
