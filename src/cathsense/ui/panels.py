"""The view's panels that are plain data: the torque history, its plot series, the fault box.

:class:`TorqueHistory` is a ring buffer the view feeds from each snapshot it reads (tens of
Hz): the contacted unit, the estimator's torque and the rendered torque (frame {0}); its
:meth:`~TorqueHistory.plot_data` gives uPlot's columns for :func:`torque_plot_series`
(x = seconds since ``t0``: uPlot's x scale is set to numbers, not dates).
"""

from __future__ import annotations

import datetime as _dt
import html
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cathsense.io.foxglove_view import unit_rgb

# the components in colours the units do not use
AXIS_RGB = ((150, 60, 170), (240, 140, 20), (70, 70, 70))


class TorqueHistory:
    """The last ``length`` samples of (t_s, unit, estimated (3,), rendered (3,)) N·m."""

    def __init__(self, n_units: int, length: int = 400) -> None:
        self.n_units = n_units
        self.t = np.zeros(length)
        self.unit = np.zeros(length, dtype=np.int64)
        self.est = np.zeros((length, 3))
        self.rend = np.zeros((length, 3))
        self.count = 0

    def add(self, t_s: float, unit: int, est_Nm: Any, rendered_Nm: Any) -> None:
        if self.count and t_s <= self.t[(self.count - 1) % len(self.t)]:
            return  # the same snapshot again
        k = self.count % len(self.t)
        self.t[k] = t_s
        self.unit[k] = unit
        self.est[k] = np.nan_to_num(np.asarray(est_Nm, float)) if unit else 0.0
        self.rend[k] = np.nan_to_num(np.asarray(rendered_Nm, float)) if unit else 0.0
        self.count += 1

    def _ordered(self, a: np.ndarray) -> np.ndarray:
        H = len(self.t)
        if self.count < H:
            return a[: self.count]
        return np.roll(a, -(self.count % H), axis=0)

    def plot_data(self, t0: float) -> tuple[np.ndarray, ...]:
        """Columns for :func:`torque_plot_series`, in N·mm: x, then |N| estimated and
        rendered per unit, then the estimated and the rendered x, y, z."""
        t = self._ordered(self.t) - t0
        unit = self._ordered(self.unit)
        est = self._ordered(self.est) * 1e3
        rend = self._ordered(self.rend) * 1e3
        cols: list[np.ndarray] = [t]
        me, mr = np.linalg.norm(est, axis=1), np.linalg.norm(rend, axis=1)
        for i in range(1, self.n_units + 1):
            cols.append(np.where(unit == i, me, 0.0))
            cols.append(np.where(unit == i, mr, 0.0))
        cols += [est[:, a] for a in range(3)] + [rend[:, a] for a in range(3)]
        return tuple(cols)


def torque_plot_series(n_units: int) -> tuple[dict[str, Any], ...]:
    """uPlot series matching :meth:`TorqueHistory.plot_data`."""
    out: list[dict[str, Any]] = [{"label": "t (s)"}]
    for i in range(1, n_units + 1):
        rgb = "rgb({},{},{})".format(*unit_rgb(i))
        out.append({"label": f"|N| est. u{i}", "stroke": rgb, "width": 2})
        out.append({"label": f"|N| rend. u{i}", "stroke": rgb, "width": 2, "dash": [6, 4]})
    for kind, dash in (("est.", None), ("rend.", [6, 4])):
        for a, name in enumerate("xyz"):
            s: dict[str, Any] = {
                "label": f"N{name} {kind}",
                "stroke": "rgb({},{},{})".format(*AXIS_RGB[a]),
                "width": 1,
            }
            if dash:
                s["dash"] = dash
            out.append(s)
    return tuple(out)


SECONDS_AXIS = {"x": {"time": False, "auto": True}}
"""uPlot scales: x in plain seconds (its default reads numbers as Unix dates)."""


def fault_html(
    fault: str | None,
    trips: Sequence[tuple[float, str]],
    t0: float,
    trip_wall_s: float | None,
    estop_pressed_at: float | None,
) -> str:
    """The fault box: what tripped, when (s since ``t0`` and wall-clock time), what resets
    it; an e-stop pressed while another fault is latched is shown too. ``trips``: the
    loop's (t_s, reason) list; ``trip_wall_s``: ``time.monotonic()`` of the last trip."""
    if fault is None:
        tail = ""
        if trips:
            t, why = trips[-1]
            tail = f"<br><small>last trip: {html.escape(why)} at t = {t - t0:.1f} s (reset)</small>"
        return (
            '<div id="fault-panel" data-state="ok" style="background:#e6f5ea;color:#135;'
            'padding:6px;border-radius:4px;border:1px solid #8c8">'
            f"<b>Running</b>: no fault latched{tail}</div>"
        )
    when = ""
    if trips:
        t, _why = trips[-1]
        when = f"tripped at t = {t - t0:.2f} s"
        if trip_wall_s is not None:
            wall = time.time() - (time.monotonic() - trip_wall_s)
            when += f" ({_dt.datetime.fromtimestamp(wall).strftime('%H:%M:%S')})"
    estop = ""
    if estop_pressed_at is not None and "e-stop" not in fault:
        estop = (
            "<br><b>E-STOP pressed</b> while this fault was latched: the robot is already "
            "held and the glove off."
        )
    return (
        '<div id="fault-panel" data-state="fault" style="background:#b00;color:#fff;'
        'padding:6px;border-radius:4px">'
        f"<b>FAULT</b>: {html.escape(fault)}<br>{when}<br>"
        "Robot held, glove off, no set-points. <b>Reset</b> clears it once the cause is "
        "gone (release an e-stop on the master first); the robot then holds where it is."
        f"{estop}</div>"
    )


def plant_status_line(plant: Any) -> str:
    """The status panel's line on a sim plant's failed solves ("" while there are none):
    each kept a stale answer, so the view says so rather than show a plant that looks
    fine. ``plant``: anything with ``failures`` and ``last_error``, or None."""
    failures = int(getattr(plant, "failures", 0) or 0)
    if not failures:
        return ""
    why = getattr(plant, "last_error", None) or "?"
    return f"  \n**plant: {failures} failed solves** (last: {why})"


__all__ = [
    "SECONDS_AXIS",
    "TorqueHistory",
    "fault_html",
    "plant_status_line",
    "torque_plot_series",
]
