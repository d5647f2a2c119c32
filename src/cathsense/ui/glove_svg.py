"""The glove as a hand diagram (SVG): the six motors at their places, live.

A right hand seen from the palm (thumb on the right). Each motor is a circle at its place
(PHYSICS.md §5, ``cathsense.render.layout``): +x palm centre, −x index fingertip, +y
little-finger root, −y thumb root, +z middle-finger root, −z thenar eminence. Its fill
grows redder and its ring larger with the amplitude (0…1); the label gives the torque
axis, the amplitude and the frequency. Every circle carries ``class="glove-motor"``,
``data-motor``, ``data-amplitude`` and ``data-frequency`` (what the browser tests read).
"""

from __future__ import annotations

import html
from collections.abc import Sequence

from cathsense.render import MOTOR_NAMES

# (x, y) in the 200 × 250 view box, and the label's side
PLACES: dict[str, tuple[float, float, str]] = {
    "palm_centre": (100.0, 160.0, "start"),
    "index_fingertip": (135.0, 24.0, "start"),
    "little_finger_root": (56.0, 108.0, "end"),
    "thumb_root": (172.0, 182.0, "start"),
    "middle_finger_root": (108.0, 106.0, "start"),
    "thenar_eminence": (132.0, 200.0, "end"),
}
AXIS_LABEL = {
    "palm_centre": "+x",
    "index_fingertip": "−x",
    "little_finger_root": "+y",
    "thumb_root": "−y",
    "middle_finger_root": "+z",
    "thenar_eminence": "−z",
}
TITLES = {
    "palm_centre": "palm centre",
    "index_fingertip": "index fingertip",
    "little_finger_root": "little-finger root",
    "thumb_root": "thumb root",
    "middle_finger_root": "middle-finger root",
    "thenar_eminence": "thenar eminence",
}

_HAND = (
    # palm, then little, ring, middle, index fingers, then the thumb (leaning out right)
    '<rect x="44" y="100" width="112" height="122" rx="28" />'
    '<rect x="46" y="54" width="20" height="62" rx="10" />'
    '<rect x="71" y="32" width="21" height="80" rx="10" />'
    '<rect x="97" y="20" width="22" height="92" rx="11" />'
    '<rect x="124" y="16" width="22" height="96" rx="11" />'
    '<rect x="150" y="130" width="26" height="78" rx="13" transform="rotate(32 160 205)" />'
)


def glove_svg(amplitudes: Sequence[float], frequencies: Sequence[float]) -> str:
    """The hand diagram for one glove command (amplitude 0…1 and frequency (Hz) per motor,
    in the order of ``MOTOR_NAMES``), as an HTML fragment ``<div id="glove-panel">``."""
    if len(amplitudes) != len(MOTOR_NAMES) or len(frequencies) != len(MOTOR_NAMES):
        raise ValueError(f"glove_svg: need {len(MOTOR_NAMES)} amplitudes and frequencies")
    parts = []
    for name, a, f in zip(MOTOR_NAMES, amplitudes, frequencies, strict=True):
        a = min(max(float(a), 0.0), 1.0) if a == a else 0.0  # NaN → off
        f = float(f) if f == f else 0.0
        x, y, side = PLACES[name]
        r = 7.0 + 7.0 * a
        red = int(255 - 35 * a)
        gb = int(235 - 215 * a)
        dx = 14.0 if side == "start" else -14.0
        label = f"{AXIS_LABEL[name]} {a:.2f}" + (f" {f:.0f} Hz" if a > 0 else "")
        parts.append(
            f"<g><title>{html.escape(TITLES[name])} ({AXIS_LABEL[name]})</title>"
            f'<circle class="glove-motor" data-motor="{name}" data-amplitude="{a:.3f}" '
            f'data-frequency="{f:.1f}" cx="{x}" cy="{y}" r="{r:.1f}" '
            f'fill="rgb({red},{gb},{gb})" stroke="#802020" stroke-width="{1 + 2 * a:.1f}" />'
            f'<text x="{x + dx}" y="{y + 4}" text-anchor="{side}" font-size="10" '
            f'font-weight="{"bold" if a > 0 else "normal"}">{html.escape(label)}</text></g>'
        )
    return (
        '<div id="glove-panel"><b>Glove</b> <span style="font-size:11px">(right hand, palm '
        "view; amplitude, frequency)</span>"
        '<svg viewBox="-45 0 320 240" width="100%" style="max-width:340px" '
        'xmlns="http://www.w3.org/2000/svg">'
        f'<g fill="#f3dcc8" stroke="#b08a70" stroke-width="1.5">{_HAND}</g>'
        + "".join(parts)
        + "</svg></div>"
    )


__all__ = ["PLACES", "glove_svg"]
