"""The CiA 402 axis of the simulated drive, without the bus: the power state machine
with a delay on every state change, profile position and cyclic synchronous position
set-points, and a first-order position response. :class:`~.drive_sim.SimDrive` puts
it on a CANopen node."""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.cia402 import State

_POWERED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)


class Cia402Axis:
    """Device-side state of one CiA 402 position axis (see :mod:`.drive_sim`).

    tau_s: time constant of the position response; start_counts: initial position;
    rated_torque_mNm, rated_current_mA: 0x6076 / 0x6075; torque_constant_Nm_per_A: for
    0x6078 = τ / K_t; clock: monotonic time in s; state_delay_s: duration of every state
    and mode change; mode_switches: False keeps 0x6061 at its old value (a quirk).
    """

    def __init__(
        self,
        *,
        tau_s: float,
        start_counts: int,
        rated_torque_mNm: int,
        rated_current_mA: int,
        torque_constant_Nm_per_A: float,
        clock: Callable[[], float],
        state_delay_s: float,
        mode_switches: bool = True,
    ) -> None:
        if not tau_s > 0:
            raise ValueError(f"tau_s: must be > 0, got {tau_s}")
        if not state_delay_s >= 0:
            raise ValueError(f"state_delay_s: must be ≥ 0, got {state_delay_s}")
        self.tau_s = float(tau_s)
        self.state_delay_s = float(state_delay_s)
        self.torque_constant_Nm_per_A = float(torque_constant_Nm_per_A)
        self._rated_torque_mNm = float(rated_torque_mNm)
        self._rated_current_mA = float(rated_current_mA)
        self._clock = clock
        self._mode_switches = mode_switches
        self._lock = threading.RLock()
        self._state = State.SWITCH_ON_DISABLED
        self._pending: tuple[State, float] | None = None  # a state change under way
        self._controlword = 0
        self._mode = 0
        self._mode_display = 0
        self._mode_due = math.inf
        self._pos = float(start_counts)
        self._target = float(start_counts)
        self._demand_counts = int(start_counts)  # 0x607A as last written
        self._t = clock()
        self._ack = False
        self._halt = False
        self._error_code = 0
        self._fault_cause = False
        self._load_torque_Nm = 0.0
        self.setpoints: list[int] = []  # pp set-points latched, in order
        self.csp_steps: deque[tuple[float, float]] = deque(maxlen=2000)  # (SYNC gap, step)
        self.position_window_counts = 10.0

    @property
    def load_torque_Nm(self) -> float:
        return self._load_torque_Nm

    @load_torque_Nm.setter
    def load_torque_Nm(self, value: float) -> None:
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"load_torque_Nm: must be finite, got {value!r}")
        self._load_torque_Nm = v

    @property
    def state(self) -> State:
        with self._lock:
            self._advance()
            return self._state

    @property
    def position_counts(self) -> float:
        with self._lock:
            self._advance()
            return self._pos

    @property
    def target_counts(self) -> float:
        return self._target

    def clear_fault_cause(self) -> None:
        self._fault_cause = False

    def _enter_fault(self, code: int, persistent: bool) -> None:
        with self._lock:
            self._advance()
            self._state, self._pending = State.FAULT, None
            self._error_code = code
            self._fault_cause = persistent
            self._ack = False

    def _fault_cleared(self) -> None:
        """Called when a fault reset completes (the node sends an EMCY reset)."""

    def _write(self, index: int, value: int) -> None:
        with self._lock:
            self._advance()
            if index == c.MODES_OF_OPERATION:
                self._mode = value
                if self._mode_switches:
                    self._mode_due = self._clock() + self.state_delay_s
            elif index == c.TARGET_POSITION:
                self._demand_counts = value
            elif index == c.CONTROLWORD:
                self._apply_controlword(value)

    def _apply_controlword(self, cw: int) -> None:
        prev = self._controlword
        self._controlword = cw
        rising = cw & ~prev
        now = self._clock()
        if self._state is State.FAULT:
            if rising & c.CW_FAULT_RESET and not self._fault_cause:
                self._pending = (State.SWITCH_ON_DISABLED, now + self.state_delay_s)
            return
        new = c.next_state(self._state, cw)  # from the state shown: a change under way
        self._pending = (new, now + self.state_delay_s) if new is not self._state else None
        self._halt = bool(cw & c.CW_HALT)
        if self._state is not State.OPERATION_ENABLED:
            self._ack = False
            return
        if self._halt:
            self._target = self._pos
            return
        if self._mode_display == c.MODE_PROFILE_POSITION:
            if rising & c.CW_NEW_SET_POINT:
                demand = float(self._demand_counts)
                self._target = self._target + demand if cw & c.CW_RELATIVE else demand
                self.setpoints.append(round(self._target))
                self._ack = True
            elif not cw & c.CW_NEW_SET_POINT:
                self._ack = False

    # -- model -----------------------------------------------------------------------
    def _advance(self) -> None:
        now = self._clock()
        if self._pending is not None and now >= self._pending[1]:
            self._move(self._pending[1])
            old, self._state, self._pending = self._state, self._pending[0], None
            if self._state is State.OPERATION_ENABLED and old is not State.OPERATION_ENABLED:
                self._target = self._pos  # enabling holds where the motor is
            if self._state is State.QUICK_STOP_ACTIVE:
                self._target = self._pos  # quick stop option 6: stop and stay holding
            if old is State.FAULT:
                self._error_code = 0
                self._fault_cleared()
            if self._state is not State.OPERATION_ENABLED:
                self._ack = False
        if now >= self._mode_due:
            self._mode_display, self._mode_due = self._mode, math.inf
        self._move(now)

    def _move(self, now: float) -> None:
        dt = now - self._t
        if dt <= 0:
            return
        self._t = now
        if self._state is State.OPERATION_ENABLED and not self._halt:
            self._pos = self._target + (self._pos - self._target) * math.exp(-dt / self.tau_s)

    def _torque_Nm(self) -> float:
        return self._load_torque_Nm if self._state in _POWERED else 0.0

    def _statusword(self) -> int:
        sw = c.STATE_BITS[self._state] | c.SW_REMOTE
        if self._state in _POWERED or self._state is State.SWITCHED_ON:
            sw |= c.SW_VOLTAGE_ENABLED
        if abs(self._pos - self._target) <= self.position_window_counts or self._halt:
            sw |= c.SW_TARGET_REACHED
        if self._ack:
            sw |= c.SW_SET_POINT_ACK
        return sw

    def _live_value(self, index: int) -> int:
        with self._lock:
            self._advance()
            if index == c.STATUSWORD:
                return self._statusword()
            if index == c.POSITION_ACTUAL:
                return _clamp(round(self._pos), 32)
            if index == c.TORQUE_ACTUAL:  # a drive without a rated torque shows 0 ‰
                rated = self._rated_torque_mNm or math.inf
                return _clamp(round(self._torque_Nm() * 1e6 / rated), 16)
            if index == c.CURRENT_ACTUAL:
                amps = self._torque_Nm() / self.torque_constant_Nm_per_A
                return _clamp(round(amps * 1e6 / (self._rated_current_mA or math.inf)), 16)
            if index == c.MODES_DISPLAY:
                return self._mode_display
            if index == c.MODES_OF_OPERATION:
                return self._mode
            if index == c.ERROR_CODE:
                return self._error_code
            if index == c.CONTROLWORD:
                return self._controlword
            if index == c.TARGET_POSITION:
                return self._demand_counts
        raise KeyError(index)


LIVE_OBJECTS = frozenset(
    (
        c.STATUSWORD,
        c.POSITION_ACTUAL,
        c.TORQUE_ACTUAL,
        c.CURRENT_ACTUAL,
        c.MODES_DISPLAY,
        c.ERROR_CODE,
        c.CONTROLWORD,
        c.MODES_OF_OPERATION,
        c.TARGET_POSITION,
    )
)


def _clamp(v: int, bits: int) -> int:
    lim = 1 << (bits - 1)
    return max(-lim, min(lim - 1, v))


__all__ = ["LIVE_OBJECTS", "Cia402Axis"]
