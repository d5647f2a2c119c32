"""Newton's method with a reusable Jacobian: FD when cold, Broyden updates when warm."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cathsense.util.types import FloatArray


@dataclass
class NewtonOutcome:
    x: FloatArray
    r: FloatArray
    J: FloatArray
    iterations: int
    evaluations: int
    converged: bool


def _norm(r: FloatArray) -> float:
    return float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else np.inf


def newton_broyden(
    f: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    J0: FloatArray | None,
    tol: float,
    max_iter: int,
) -> NewtonOutcome:
    """Solve f(x) = 0 (scaled, ∞-norm below tol).

    J0 is a Jacobian to reuse (warm start) or None (an FD Jacobian is formed). Broyden's rank-one
    update keeps it current; a backtracking line search guards the step, and a stalled or
    rejected step re-forms the FD Jacobian once before the step is halved further.
    """
    x = x0.copy()
    r = f(x)
    evals = 1
    fresh = J0 is None
    J = jac(x) if J0 is None else J0.copy()
    evals += 0 if J0 is not None else x.size + 1
    nr = _norm(r)
    it = 0
    while nr > tol and it < max_iter:
        it += 1
        try:
            dx = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        t = 1.0
        accepted = False
        while t > 1.0 / 256.0:
            xn = x + t * dx
            rn = f(xn)
            evals += 1
            nn = _norm(rn)
            if nn < (1.0 - 1e-4 * t) * nr or nn <= tol:
                accepted = True
                break
            if not fresh:
                break  # a stale Jacobian: re-form it rather than shorten a bad direction
            t *= 0.5
        if not accepted:
            if not fresh:
                J = jac(x)
                evals += x.size + 1
                fresh = True
                continue
            return NewtonOutcome(x, r, J, it, evals, False)
        s = xn - x
        J += np.outer((rn - r) - J @ s, s) / float(s @ s)
        fresh = fresh and nn < 0.5 * nr  # slow progress means the update is drifting
        x, r, nr = xn, rn, nn
    return NewtonOutcome(x, r, J, it, evals, nr <= tol)
