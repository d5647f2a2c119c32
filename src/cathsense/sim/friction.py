"""Capstan friction of the cables in the motors hold (issue 9, part 1; PHYSICS.md §3).

A cable sliding through its guide holes loses tension along the angle Θ its path turns
through: the catheter shaft's own bend (``SimOptions.shaft_wrap_rad``) plus the bend of every
unit it crosses, Θ_ij = shaft + Σ_{k≤i} β_k. Sliding towards the motor (its material leaving
the robot), the end-disk tension is T_end = T_motor·exp(−μ_k Θ); sliding away (material drawn
into the robot), T_end = T_motor·exp(+μ_k Θ). A cable that does not slide is stuck. Its end
tension may then be anything within the static band
T_motor·exp(−μ_s Θ) ≤ T_end ≤ T_motor·exp(+μ_s Θ).

Cable model (the rod is loaded by T_end along the whole path inside the robot): two segments
of uniform tension, the path inside the robot ℓ_in (from the solve) at T_end and the motor
side ℓ_routed at T_motor, with the friction lumped at the junction. The cable's unstretched
length ℓ_free (drum → termination, fixed by the motor angle) splits exactly between them:
λ = ℓ_in/(1 + T_end/EA) inside, ℓ_free − λ = ℓ_routed/(1 + T_motor/EA) outside. Slip is what
crosses the junction, Δλ between two solves: Δλ < 0 is sliding towards the motor, Δλ > 0
away. Whatever the tensions do: a contact load that bends the unit further pulls the outer
cables into the robot (Δλ > 0), while their end tensions rise.

Incremental policy (the plant needs its last state, :class:`FrictionState`):

- stuck: zero slip, λ keeps its last value, so T_end = EA·(ℓ_in/λ − 1) and
  T_motor = EA·(ℓ_routed/(ℓ_free − λ) − 1). It stays stuck while T_end/T_motor lies inside the
  static band; below the band it slides towards the motor, above it away;
- sliding (kinetic μ_k, T_end/T_motor = e^(∓μ_k Θ)): it keeps sliding while its slip has the
  sign of its mode; a slip of the other sign means it reverses, and it sticks first.

The states of all cables are settled by an active-set loop: solve, check every cable, switch
the inconsistent ones, and solve again (warm) until none switches. μ = 0 is exactly the
frictionless plant (one uniform tension). With no previous state, the cables are taken as
just reeled in (all sliding towards the motors).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.sim.model import SimOptions
from cathsense.sim.problem import Problem
from cathsense.sim.results import FrictionState, SimResult, SimulationError
from cathsense.util.types import FloatArray

IntArray = NDArray[np.int64]
# one motors-hold solve of a problem: (problem, initial guess, warm start) -> result
RunFn = Callable[[Problem, Callable[[], FloatArray], bool], SimResult]
MAX_ROUNDS = 12
SWITCH_RTOL = 1e-9


def wrap_angles(q: FloatArray, shaft_wrap_rad: float) -> FloatArray:
    """Θ_ij = shaft + Σ_{k≤i} β_k; q (N, 2) → (N, 3)."""
    theta = shaft_wrap_rad + np.cumsum(q[:, 1])
    return np.repeat(theta[:, None], 3, axis=1)


def split_cable(
    cable: CableParams, prob: Problem, res: SimResult, mode: IntArray, lam_prev: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(λ inside (N, 3), motor-side tensions (N, 3), wrap angles (N, 3)) of a solved hold.

    Stuck cables keep λ_prev exactly (the solve held it); sliding ones take λ from the solved
    path and end tension, and their motor side from the capstan ratio.
    """
    EA, routed, opt = cable.axial_stiffness_N, cable.routed_length_m, cable.options
    wrap = wrap_angles(res.q, opt.shaft_wrap_rad)
    free = prob.mot[:, :, 0]
    T = res.tensions_N
    lam = res.cable_path_m / (1.0 + T / EA)
    Tm = T * np.exp(mode * opt.friction_mu_kinetic * wrap)
    stuck = mode == 0
    lam[stuck] = lam_prev[stuck]
    Tm[stuck] = EA * (routed / (free[stuck] - lam[stuck]) - 1.0)
    return lam, Tm, wrap


def next_modes(
    mode: IntArray,
    T_end: FloatArray,
    T_motor: FloatArray,
    wrap: FloatArray,
    slip: FloatArray,
    slip_tol: FloatArray,
    mu_s: float,
) -> IntArray:
    """The policy of the module docstring: each cable's state consistent with this solve.

    slip (N, 3): Δλ over the step (> 0: drawn into the robot). Margins (SWITCH_RTOL on the
    band, slip_tol on the slip) keep a cable that sits on a limit (to round-off) in its
    state, so the active set cannot flip on solver noise.
    """
    new = mode.copy()
    band = 1.0 + SWITCH_RTOL
    upper = T_motor * np.exp(mu_s * wrap) * band
    lower = T_motor * np.exp(-mu_s * wrap) / band
    stuck = mode == 0
    new[stuck & (T_end < lower)] = 1  # the motor side pulls harder than friction can hold
    new[stuck & (T_end > upper)] = -1  # the robot side does
    new[(mode == 1) & (slip > slip_tol)] = 0  # the slide would reverse: it sticks first
    new[(mode == -1) & (slip < -slip_tol)] = 0
    return new


@dataclass(frozen=True)
class CableParams:
    """What the friction policy needs of the robot's cables: EA (N), the motor-side routed
    length ℓ_routed (m), the simulator's options (wrap of the shaft, μ_s, μ_k)."""

    axial_stiffness_N: float
    routed_length_m: float
    options: SimOptions


def solve_with_friction(
    run: RunFn,
    cable: CableParams,
    n_units: int,
    prob: Problem,
    guess: Callable[[], FloatArray],
    warm: bool,
    previous: FrictionState | None,
) -> SimResult:
    """The motors hold with capstan friction: the active-set loop of the module docstring."""
    N = n_units
    if previous is None:
        mode = np.ones((N, 3), dtype=np.int64)
        lam_prev = np.full((N, 3), np.nan)
    else:
        mode = np.asarray(previous.mode, dtype=np.int64).copy()
        lam_prev = np.asarray(previous.unstretched_inside_m, dtype=float)
        if mode.shape != (N, 3) or lam_prev.shape != (N, 3):
            raise ValueError(f"previous: friction state of shape ({N}, 3) expected")
        if not np.all(np.isfinite(lam_prev) & (lam_prev > 0)):
            raise ValueError("previous.unstretched_inside_m: must be finite and > 0")
    slip_tol = SWITCH_RTOL * np.nan_to_num(lam_prev, nan=0.0)
    seen: set[bytes] = set()
    for _ in range(MAX_ROUNDS):
        mot = prob.mot.copy()
        mot[:, :, 1] = mode
        mot[:, :, 2] = np.nan_to_num(lam_prev, nan=1.0)  # read by stuck cables only
        step = dataclasses.replace(prob, mot=mot)
        res = run(step, guess, warm)
        lam, T_motor, wrap = split_cable(cable, step, res, mode, lam_prev)
        if previous is None:
            slip = np.zeros((N, 3))
            new = mode  # no history: the cables were just reeled in
        else:
            slip = lam - lam_prev
            new = next_modes(
                mode,
                res.tensions_N,
                T_motor,
                wrap,
                slip,
                slip_tol,
                cable.options.friction_mu_static,
            )
        if np.array_equal(new, mode):
            state = FrictionState(res.tensions_N.copy(), T_motor, wrap, mode.copy(), lam, slip)
            return dataclasses.replace(res, friction=state)
        seen.add(mode.tobytes())
        if new.tobytes() in seen:
            raise SimulationError(
                f"motors hold: cable friction states cycle ({mode.ravel()} ↔ {new.ravel()})"
            )
        mode = new
        warm = True
    raise SimulationError(f"motors hold: cable friction states did not settle in {MAX_ROUNDS}")
