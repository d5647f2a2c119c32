"""The ``gamepad`` master (pygame/SDL joystick; ``pip install cathsense[gamepad]``).

Rate control, integrated in :func:`integrate` (pure, tested without a pad):

- left stick x → α rate (``alpha_rate_rad_s`` at full deflection), left stick y (up) →
  β rate; a dead zone of ``deadzone`` of the travel;
- shoulder buttons L/R (4/5) → select the previous/next unit (on press);
- button A (0) held → clutch engaged (release to reposition without moving the robot);
- button B (1) → e-stop (latched in the input until the loop clears it).

Button and axis numbers are SDL's defaults for Xbox-layout pads; pass ``mapping`` to
change them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from cathsense.devices.master.base import MasterDevice, MasterError, MasterInput, import_extra


@dataclass
class GamepadMapping:
    axis_alpha: int = 0
    axis_beta: int = 1
    button_clutch: int = 0
    button_estop: int = 1
    button_prev_unit: int = 4
    button_next_unit: int = 5


@dataclass
class PadState:
    """Integrated joint targets per unit (0-based), rad."""

    n_units: int
    unit: int = -1
    targets: list[tuple[float, float]] = field(default_factory=list)
    prev_buttons: tuple[bool, ...] = ()
    estop: bool = False

    def __post_init__(self) -> None:
        if self.unit < 0:
            self.unit = self.n_units - 1
        if not self.targets:
            self.targets = [(0.0, 0.0)] * self.n_units


def _dead(v: float, deadzone: float) -> float:
    if not math.isfinite(v) or abs(v) <= deadzone:
        return 0.0
    return math.copysign((abs(v) - deadzone) / (1.0 - deadzone), v)


def integrate(
    state: PadState,
    axes: Sequence[float],
    buttons: Sequence[bool],
    dt_s: float,
    *,
    mapping: GamepadMapping,
    alpha_rate_rad_s: float,
    beta_rate_rad_s: float,
    beta_max_rad: float,
    deadzone: float,
) -> bool:
    """Advance ``state`` by one pad sample; returns the clutch (engaged) flag."""
    pressed = tuple(bool(b) for b in buttons)
    prev = state.prev_buttons or tuple(False for _ in pressed)

    def edge(i: int) -> bool:
        return i < len(pressed) and pressed[i] and not (i < len(prev) and prev[i])

    if edge(mapping.button_prev_unit):
        state.unit = max(0, state.unit - 1)
    if edge(mapping.button_next_unit):
        state.unit = min(state.n_units - 1, state.unit + 1)
    if edge(mapping.button_estop):
        state.estop = True
    clutch = mapping.button_clutch < len(pressed) and pressed[mapping.button_clutch]
    state.prev_buttons = pressed
    if clutch and dt_s > 0:
        ax = lambda i: _dead(float(axes[i]), deadzone) if i < len(axes) else 0.0  # noqa: E731
        a, b = state.targets[state.unit]
        a = math.remainder(a + ax(mapping.axis_alpha) * alpha_rate_rad_s * dt_s, 2 * math.pi)
        b = b - ax(mapping.axis_beta) * beta_rate_rad_s * dt_s  # stick up is negative in SDL
        state.targets[state.unit] = (a, min(max(b, 0.0), beta_max_rad))
    return bool(clutch)


class GamepadMaster(MasterDevice):
    """A pygame joystick as a rate-control master (see the module docstring)."""

    interface = "gamepad"

    def __init__(
        self,
        n_units: int,
        index: int = 0,
        beta_max_rad: float = math.radians(90.0),
        alpha_rate_rad_s: float = math.radians(90.0),
        beta_rate_rad_s: float = math.radians(30.0),
        deadzone: float = 0.1,
        mapping: GamepadMapping | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._pg: Any = import_extra("pygame", "gamepad", "gamepad")
        pg = self._pg
        pg.init()
        pg.joystick.init()
        if pg.joystick.get_count() <= index:
            raise MasterError(f"index: no gamepad {index} ({pg.joystick.get_count()} connected)")
        self._js = pg.joystick.Joystick(index)
        self._js.init()
        self.state = PadState(n_units)
        self.mapping = mapping or GamepadMapping()
        self._opts = {
            "alpha_rate_rad_s": alpha_rate_rad_s,
            "beta_rate_rad_s": beta_rate_rad_s,
            "beta_max_rad": beta_max_rad,
            "deadzone": deadzone,
        }
        self._clock = clock
        self._t = clock()

    def read(self) -> MasterInput:
        self._pg.event.pump()
        now = self._clock()
        axes = [self._js.get_axis(i) for i in range(self._js.get_numaxes())]
        buttons = [bool(self._js.get_button(i)) for i in range(self._js.get_numbuttons())]
        clutch = integrate(
            self.state, axes, buttons, now - self._t, mapping=self.mapping, **self._opts
        )
        self._t = now
        return MasterInput(
            now,
            "joint",
            self.state.unit,
            self.state.targets[self.state.unit],
            None,
            clutch,
            self.state.estop,
        )

    def close(self) -> None:
        self._js.quit()
