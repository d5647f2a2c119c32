"""The operator at the master: the interface the runner drives, and a simulated person.

Interface. Each control step the runner gives the operator a :class:`Cue` holding
only what the trial's condition renders — the glove command (``vibrotactile``) or
the torque the master renders on the hand (``torque``) — and gets back an
:class:`Action`: the master's rotation increment (3,) rad in the master frame,
which the runner maps 1:1 onto a rotation of the driven unit in frame {0}
(master frame aligned with {0}), and whether "end" was pressed. A person at a real
master does not go through this interface: their trials run in the teleoperation
runtime (:class:`cathsense.study.human.RuntimeTrials`).

The simulated operator (:class:`SimulatedOperator`, parameters :class:`OperatorParams`)
is a small, documented model, not a fit to the article:

* **Perception** of the condition's channel only.
  - *vibrotactile*: a motor is felt when it is on (the glove's per-subject
    calibration sets its threshold at the subject's detection threshold). Its
    location gives the sign of that axis (six distinct sites: localisation taken
    as exact); its frequency f = k·|M| is read with a Weber fraction ``vib_weber``
    (vibration-frequency discrimination ≈ 20–30 %), so |M_a| ≈ f/k·(1 + w·ξ).
  - *torque*: the torque on the hand τ is felt above ``torque_threshold_Nmm``; its
    magnitude with Weber fraction ``torque_weber`` (force/torque JND ≈ 7–15 %), its
    direction with an angular error of std ``torque_direction_deg`` (force-direction
    discrimination ≈ 20–30°) that drifts slowly (AR(1), 0.5 s). The operator knows
    from training that the master renders −k·N, so the contact torque is −τ/k.
  - Every percept reaches the decision ``reaction_s`` late (a FIFO of percepts).
* **Strategy** (the same in both conditions): move along the perceived contact
  torque — the direction in which the contact pushes the unit, which lifts it off —
  at speed ``speed_rad_s``·clip(|N̂|/``ref_Nmm``, ``min_speed_frac``, 1); when nothing
  has been felt for ``confirm_s``, press "end". Motor noise: signal-dependent
  (std ``motor_noise_frac``·speed per axis) plus tremor ``tremor_rad_s``.
* **The hand on the master** (*torque* only). The rendered torque also moves the
  master: the hand holds it like a spring-damper (stiffness ``hand_stiffness_Nm_per_rad``,
  time constant ``hand_tau_s``), so the master, and the unit with it, is displaced by
  τ/K_h beyond what the operator intends. With the master rendering −k·N (PHYSICS.md
  §5, N the contact's torque on the robot) this displacement drives the unit back into
  the contact; the operator does not cancel it. Under *vibrotactile* feedback the
  master carries no torque and follows the hand's intent only.

The population: :func:`sample_params` draws one subject's parameters from the
distributions in :data:`POPULATION` (means and spreads from the figures quoted
above and typical reaction and tremor values); nothing in it was adjusted to make
either condition win.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from cathsense.render.layout import motor_axis
from cathsense.render.vibrotactile import GloveCommand
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class Cue:
    """What the operator can sense at ``t_s``. Exactly one of glove / master_torque_Nm is
    set (the other channel is not rendered in this condition).

    glove: the command on the glove; master_torque_Nm: (3,) torque on the hand, N·m,
    master frame; torque_gain: k of −k·N (known to the operator from training);
    glove_k_Hz_per_Nmm: the glove's frequency code (known from training).
    """

    t_s: float
    glove: GloveCommand | None = None
    master_torque_Nm: FloatArray | None = None
    torque_gain: float = 1.0
    glove_k_Hz_per_Nmm: float = 4.0


@dataclass(frozen=True)
class Action:
    """master_delta_rad: (3,) master rotation this step (master frame); end: "end" pressed."""

    master_delta_rad: FloatArray
    end: bool = False


class Operator(Protocol):
    """Someone at the master. ``begin_trial`` resets per-trial state."""

    def begin_trial(self, condition: str, seed: int) -> None: ...

    def step(self, cue: Cue, dt_s: float) -> Action: ...

    def describe(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class OperatorParams:
    """One simulated subject (see the module docstring for each parameter's role)."""

    reaction_s: float = 0.30
    speed_rad_s: float = 0.25
    ref_Nmm: float = 40.0
    min_speed_frac: float = 0.3
    confirm_s: float = 1.0
    vib_weber: float = 0.25
    torque_threshold_Nmm: float = 5.0
    torque_weber: float = 0.12
    torque_direction_deg: float = 20.0
    motor_noise_frac: float = 0.15
    tremor_rad_s: float = 0.005
    hand_stiffness_Nm_per_rad: float = 1.0
    hand_tau_s: float = 0.08

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"OperatorParams.{name}: must be finite and >= 0 (got {value})")
        for name in ("speed_rad_s", "hand_stiffness_Nm_per_rad", "ref_Nmm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"OperatorParams.{name}: must be > 0")


# name -> (mean, std, lower clip, upper clip): a normal clipped to a plausible range
POPULATION: dict[str, tuple[float, float, float, float]] = {
    "reaction_s": (0.30, 0.06, 0.15, 0.60),
    "speed_rad_s": (0.25, 0.07, 0.08, 0.50),
    "ref_Nmm": (40.0, 10.0, 15.0, 80.0),
    "confirm_s": (1.0, 0.3, 0.3, 3.0),
    "vib_weber": (0.25, 0.05, 0.10, 0.45),
    "torque_threshold_Nmm": (5.0, 1.5, 1.0, 10.0),
    "torque_weber": (0.12, 0.03, 0.05, 0.25),
    "torque_direction_deg": (20.0, 5.0, 8.0, 35.0),
    "motor_noise_frac": (0.15, 0.04, 0.05, 0.30),
    "hand_stiffness_Nm_per_rad": (1.0, 0.3, 0.3, 3.0),
}


def sample_params(rng: np.random.Generator) -> OperatorParams:
    """One subject drawn from :data:`POPULATION`."""
    vals = {k: float(np.clip(rng.normal(m, s), lo, hi)) for k, (m, s, lo, hi) in POPULATION.items()}
    return OperatorParams(**vals)


def perceive_glove(
    cmd: GloveCommand, k_Hz_per_Nmm: float, weber: float, rng: np.random.Generator
) -> FloatArray:
    """Contact torque (3,) N·m in frame {0} as read from the glove (zero = nothing felt)."""
    out = np.zeros(3)
    for ch, (f, a) in enumerate(zip(cmd.frequency_Hz, cmd.amplitude, strict=True)):
        if a <= 0.0:
            continue
        axis, sign = motor_axis(ch)
        mag = max(0.0, f / k_Hz_per_Nmm * (1.0 + weber * rng.standard_normal()))
        out[axis] += sign * mag * 1e-3
    return out


def _rotate_random(v: FloatArray, angle: float, axis_seed: FloatArray) -> FloatArray:
    """Rotate v by ``angle`` about the unit axis ⊥ v closest to ``axis_seed``."""
    n = float(np.linalg.norm(v))
    if n == 0.0 or angle == 0.0:
        return v
    u = v / n
    ax = axis_seed - u * float(axis_seed @ u)
    na = float(np.linalg.norm(ax))
    if na < 1e-12:
        return v
    ax /= na
    return n * (u * math.cos(angle) + np.cross(ax, u) * math.sin(angle))


class SimulatedOperator:
    """The model of the module docstring. ``params`` fixed per subject."""

    def __init__(self, params: OperatorParams, subject: str = "") -> None:
        self.params = params
        self.subject = subject
        self.begin_trial("vibrotactile", 0)

    def describe(self) -> dict[str, Any]:
        return {"model": "SimulatedOperator", "subject": self.subject, **asdict(self.params)}

    def begin_trial(self, condition: str, seed: int) -> None:
        self.condition = condition
        self.rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, FloatArray]] = deque()
        self._quiet_since: float | None = None
        self._latest: FloatArray | None = None
        self._hand = np.zeros(3)  # master displacement by the rendered torque (rad)
        self._dir_axis = self.rng.standard_normal(3)
        self._dir_err = 0.0

    def _percept(self, cue: Cue, dt_s: float) -> FloatArray:
        p = self.params
        if cue.glove is not None:
            return perceive_glove(cue.glove, cue.glove_k_Hz_per_Nmm, p.vib_weber, self.rng)
        if cue.master_torque_Nm is None:
            return np.zeros(3)
        tau = np.asarray(cue.master_torque_Nm, dtype=float)
        mag = float(np.linalg.norm(tau))
        # slowly drifting direction error (AR(1), 0.5 s correlation)
        a = math.exp(-dt_s / 0.5)
        sd = math.radians(p.torque_direction_deg)
        self._dir_err = a * self._dir_err + math.sqrt(1 - a * a) * sd * self.rng.standard_normal()
        self._dir_axis = a * self._dir_axis + math.sqrt(1 - a * a) * self.rng.standard_normal(3)
        if mag * 1e3 <= p.torque_threshold_Nmm or cue.torque_gain <= 0:
            return np.zeros(3)
        felt = tau * (1.0 + p.torque_weber * self.rng.standard_normal())
        felt = _rotate_random(felt, self._dir_err, self._dir_axis)
        return -felt / cue.torque_gain  # trained: the master renders −k·N

    def step(self, cue: Cue, dt_s: float) -> Action:
        p = self.params
        self._queue.append((cue.t_s, self._percept(cue, dt_s)))
        while self._queue and self._queue[0][0] <= cue.t_s - p.reaction_s + 1e-9:
            self._latest = self._queue.popleft()[1]
        percept = self._latest
        delta = np.zeros(3)
        end = False
        if percept is None:  # nothing has reached the decision yet: hold still
            pass
        elif float(np.linalg.norm(percept)) > 0.0:
            self._quiet_since = None
            mag = float(np.linalg.norm(percept))
            speed = p.speed_rad_s * min(1.0, max(p.min_speed_frac, mag * 1e3 / p.ref_Nmm))
            vel = speed * percept / mag
            noise = p.motor_noise_frac * speed + p.tremor_rad_s
            delta = (vel + noise * self.rng.standard_normal(3)) * dt_s
        else:
            if self._quiet_since is None:
                self._quiet_since = cue.t_s
            delta = p.tremor_rad_s * self.rng.standard_normal(3) * dt_s
            end = cue.t_s - self._quiet_since >= p.confirm_s
        if cue.master_torque_Nm is not None:
            # the hand as spring-damper: the rendered torque displaces the master
            target = np.asarray(cue.master_torque_Nm, dtype=float) / p.hand_stiffness_Nm_per_rad
            new = self._hand + (target - self._hand) * (1.0 - math.exp(-dt_s / p.hand_tau_s))
            delta = delta + (new - self._hand)
            self._hand = new
        return Action(delta, end)
