"""Capstan friction of the cables in the motors hold (issue 9, part 1; PHYSICS.md §3).

A cable sliding through its guide holes loses tension along the angle Θ its path turns
through: the catheter shaft's own bend (``SimOptions.shaft_wrap_rad``) plus the bend of every
unit it crosses, Θ_ij = shaft + Σ_{k≤i} β_k. Sliding towards the motor (reeling in), the
end-disk tension is T_end = T_motor·exp(−μ_k Θ); sliding away (releasing),
T_end = T_motor·exp(+μ_k Θ). A cable that does not slide is stuck. Its end tension may then be
anything within the static band T_motor·exp(−μ_s Θ) ≤ T_end ≤ T_motor·exp(+μ_s Θ).

Deterministic policy (the plant needs its last state, :class:`FrictionState`):

- stuck: the end tension keeps its last value, and the motor-side tension follows from the
  cable's stretch. The cable stays stuck while that keeps it inside the static band. Past the
  upper limit it slides towards the motor, past the lower limit away from it;
- sliding (kinetic μ_k): it keeps sliding while its end tension moves the same way (rises when
  sliding towards the motor, falls when sliding away), otherwise it sticks.

The states of all cables are settled by an active-set loop: solve, check every cable, switch
the inconsistent ones, and solve again (warm) until none switches. Cable stretch: the tension
varies along a sliding cable, and where it varies depends on where the bends are. The elastic
law uses the mean of the two end tensions: EA·stretch/ℓ_free = (T_motor + T_end)/2. The cable
is exact at μ = 0 (T_motor = T_end), and the error is second order in μΘ otherwise.
With no previous state, the cables are taken as just reeled in (all sliding towards the
motors).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cathsense.sim.results import SimResult, SimulationError

if TYPE_CHECKING:
    from cathsense.sim.solve import Problem, Simulator

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
MAX_ROUNDS = 12
SWITCH_RTOL = 1e-9


@dataclass(frozen=True)
class FrictionState:
    """The cables' friction state after a motors-hold solve, for the next one.

    tension_end_N, tension_motor_N (N, 3); wrap_rad (N, 3) the wrap angles Θ_ij; mode (N, 3):
    +1 sliding towards the motor, −1 sliding away, 0 stuck.
    """

    tension_end_N: FloatArray
    tension_motor_N: FloatArray
    wrap_rad: FloatArray
    mode: IntArray


def wrap_angles(q: FloatArray, shaft_wrap_rad: float) -> FloatArray:
    """Θ_ij = shaft + Σ_{k≤i} β_k; q (N, 2) → (N, 3)."""
    theta = shaft_wrap_rad + np.cumsum(q[:, 1])
    return np.repeat(theta[:, None], 3, axis=1)


def motor_tensions(
    sim: Simulator, prob: Problem, res: SimResult, mode: IntArray
) -> tuple[FloatArray, FloatArray]:
    """(motor-side tensions (N, 3), wrap angles (N, 3)) of a solved motors hold."""
    kp, opt = sim.kp, sim.options
    wrap = wrap_angles(res.q, opt.shaft_wrap_rad)
    free = prob.mot[:, :, 0]
    elastic = kp.sc[3] * (kp.sc[4] + res.cable_path_m - free) / free
    Tm = res.tensions_N * np.exp(mode * opt.friction_mu_kinetic * wrap)
    stuck = mode == 0
    Tm[stuck] = 2.0 * elastic[stuck] - res.tensions_N[stuck]
    return Tm, wrap


def next_modes(
    mode: IntArray,
    T_end: FloatArray,
    T_motor: FloatArray,
    wrap: FloatArray,
    T_prev: FloatArray,
    mu_s: float,
) -> IntArray:
    """The policy of the module docstring: each cable's state consistent with this solve.

    A relative margin of SWITCH_RTOL keeps a cable that sits on a limit (to round-off) in its
    state, so the active set cannot flip on solver noise.
    """
    new = mode.copy()
    band = 1.0 + SWITCH_RTOL
    upper = T_motor * np.exp(mu_s * wrap) * band
    lower = T_motor * np.exp(-mu_s * wrap) / band
    stuck = mode == 0
    new[stuck & (T_end < lower)] = 1  # the motor pulls harder than friction can hold
    new[stuck & (T_end > upper)] = -1
    new[(mode == 1) & (T_end * band < T_prev)] = 0  # the slide would reverse: it sticks first
    new[(mode == -1) & (T_end > T_prev * band)] = 0
    return new


def solve_with_friction(
    sim: Simulator,
    prob: Problem,
    guess: Callable[[], FloatArray],
    warm: bool,
    previous: FrictionState | None,
) -> SimResult:
    """The motors hold with capstan friction: the active-set loop of the module docstring."""
    N = sim.robot.n_units
    if previous is None:
        mode = np.ones((N, 3), dtype=np.int64)
        T_prev = np.zeros((N, 3))
    else:
        mode = np.asarray(previous.mode, dtype=np.int64).copy()
        T_prev = np.asarray(previous.tension_end_N, dtype=float)
        if mode.shape != (N, 3) or T_prev.shape != (N, 3):
            raise ValueError(f"previous: friction state of shape ({N}, 3) expected")
    seen: set[bytes] = set()
    for _ in range(MAX_ROUNDS):
        mot = prob.mot.copy()
        mot[:, :, 1] = mode
        mot[:, :, 2] = T_prev
        step = dataclasses.replace(prob, mot=mot)
        res = sim._run(step, guess, warm)
        T_motor, wrap = motor_tensions(sim, step, res, mode)
        new = next_modes(
            mode, res.tensions_N, T_motor, wrap, T_prev, sim.options.friction_mu_static
        )
        if previous is None:
            new[:] = 1  # no history: the cables were just reeled in
        if np.array_equal(new, mode):
            state = FrictionState(res.tensions_N.copy(), T_motor, wrap, mode.copy())
            return dataclasses.replace(res, friction=state)
        seen.add(mode.tobytes())
        if new.tobytes() in seen:
            raise SimulationError(
                f"motors hold: cable friction states cycle ({mode.ravel()} ↔ {new.ravel()})"
            )
        mode = new
        warm = True
    raise SimulationError(f"motors hold: cable friction states did not settle in {MAX_ROUNDS}")
