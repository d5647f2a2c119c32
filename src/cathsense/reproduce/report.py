"""report.md: the checks side by side with the article, with honest sentences."""

from __future__ import annotations

from typing import Any


def _f(x: Any, nd: int = 2) -> str:
    if x is None:
        return "—"
    if isinstance(x, dict):
        # unit numbers read "u1: …"; named entries keep their names
        return " / ".join(
            f"{'u' if str(k).isdigit() else ''}{k}: {_f(v, nd)}" for k, v in x.items()
        )
    return f"{x:.{nd}f}"


def _dirs(d: dict[str, Any]) -> str:
    parts = []
    for k, v in d.items():
        parts.append(f"{k}: ({_dirs(v)})" if isinstance(v, dict) else f"{k} {_f(v)}")
    return "; ".join(parts)


def _verdict(p: Any) -> str:
    return {True: "yes", False: "**no**", None: "n/a"}[p]


def _sentence(key: str, r: dict[str, Any]) -> str:
    bm = r.get("by_model", {})
    if key == "A":
        return (
            "The fast model's driving force against the rod's, α = 0, β 0–90°. "
            f"Reference tendon path: {r.get('tendon_path', 'continuous')}."
        )
    if key == "B":
        return "Every cable's force at β = 30°, α 0–360°."
    if key == "C-moment":
        return (
            "Pure end-disk moments ⊥ z_0 (about the bending axis, in the bending plane, between), "
            "10–60 N·mm, five configurations. About the bending axis every model is exact; moments "
            "with a component along the backbone twist the NiTi rod (G·J ≈ 0.75·E·I), and the twist "
            "rotates the large bending moment the cables already carry. That coupling is neither in "
            "eq. 19 nor in the non-twisting mean form, and it is strongly nonlinear at these loads: "
            f"eq. 19 max {_f(bm.get('eq19_error_pct'))} %, cc-mean {_f(bm.get('cc-mean_error_pct'))} %, "
            f"linearised rod {_f(bm.get('cosserat_error_pct'))} %, experimental nonlinear torsion model "
            f"(cc-twist) {_f(bm.get('cc-twist_error_pct'))} %. We miss the 1 % target; the gap is "
            "torsion, as PHYSICS.md §4b predicts. The twist itself is modelled well (cc-twist's end-disk "
            "twist agrees with the rod's within a few per cent), but at 10–60 N·mm the loads are of the "
            "order of the bending moments the cables already hold, the shape leaves the circular arc, "
            "and near-torsional moments (the bending-plane direction at large β) are barely observable."
        )
    if key == "C-force":
        fnd = r.get("finding", {})
        ratios = ", ".join(
            f"σ = {x['sigma']}: {x['ratio']:.3f}" for x in fnd.get("point_force_ratio", [])
        )
        return (
            "Point forces at σ = 0.33, 0.67, 1 on one unit. The cables read the mean over the arc of "
            f"the contact's moment, not the moment at o_0: on the rod the ratio is {ratios} "
            "(the mean form predicts σ/2). The article's contact torque therefore falls "
            f"{_f(r['max_error_pct'], 1)} % short of the torque about o_0 at worst. A single unit has two "
            "equations for three unknowns (force and point): the torque about o_0 is not observable, and "
            "the estimator says so instead of guessing."
        )
    if key == "D-moment":
        return (
            "Three units, D1–D3 (the moving unit 0→60°, the others at 30°, α = 0), pure moments at "
            f"the contacted unit's end disk. Contact unit identified in {_f(r['identified_pct'], 0)} % "
            f"of cases; units distal of the contact unchanged: {r['distal_unchanged']}. "
            "Moments about the bending axis are exact; the 45° ones twist the proximal units, which "
            "turns every distal frame about the backbone (tens of degrees at 60 N·mm), so the cables of "
            "unit c read the moment in a rotated frame. cc-twist models that rotation; by model (max %): "
            f"{_dirs(r.get('by_model', {}))}."
        )
    if key == "D-force":
        return (
            "Point forces on the contacted unit. For units 2 and 3 the estimator solves force and "
            f"point from all proximal units: torque about o_(c−1) max {_f(r['torque_error_pct'])} %, "
            f"point within {_f(r['point_error_pct_of_length'])} % of the unit length, force magnitude "
            f"{_f(r['force_error_pct'])} %. Forces with a component out of the bending plane twist the "
            "units proximal of the contact, which the constant-curvature observation model neglects. "
            "For unit 1 only the article's contact torque exists; its error against the true torque "
            f"is {_f(r['max_error_pct'].get('1'))} %."
        )
    if key == "E":
        return (
            "Motors hold with elastic cables, 0.5 % tension noise through the motor model, model "
            "baseline, a point-force ramp to 60 N·mm in three phases. With the contact point known "
            "(the bench fixture's position) the single unit's torque about o_0 is observable; that "
            "error is scored against full scale. The article's contact torque on the same data errs "
            f"by up to {_f(r.get('article_error_pct'), 1)} % (the σ/2 effect)."
        )
    if key == "H":
        return _sentence_h(r)
    return ""


def _sentence_h(r: dict[str, Any]) -> str:
    from cathsense.reproduce.check_h import describe

    return describe(r)


def render_report(results: dict[str, Any], elapsed_s: float) -> str:
    lines = [
        "# cathsense reproduce: the article's checks against the Cosserat reference",
        "",
        "Every figure compares the fast model or the estimator (constant-curvature mean form, "
        "`cc-mean`, independent of the reference) with the Cosserat-rod reference simulator. "
        "Where the torsion-aware linearised rod (`cosserat`) is shown, it shares the reference's "
        "physics: its error measures linearisation only.",
        "",
        "| check | ours (max error %) | article % | target % | met |",
        "|---|---|---|---|---|",
    ]
    for key, r in results.items():
        lines.append(
            f"| {key} | {_f(r['max_error_pct'])} | {_f(r.get('article_pct'))} | "
            f"{_f(r.get('target_pct'))} | {_verdict(r.get('passed'))} |"
        )
    lines += ["", f"Run time {elapsed_s:.1f} s.", ""]
    for key, r in results.items():
        lines += [f"## {key}", "", _sentence(key, r), ""]
        if r.get("by_direction"):
            lines += ["By load direction (cc-mean, max error %): " + _dirs(r["by_direction"]), ""]
    if "C-force" in results:
        fnd = results["C-force"].get("finding", {})
        lines += [
            "## The finding of PHYSICS.md §4",
            "",
            "The article equates the change of a unit's driving torque with the contact torque about "
            "its base (eq. 19). Under position control the cable lengths are held and the cables read "
            "the mean over the arc of the contact's moment. Measured on the reference rod here:",
            "",
            "| σ | ΔM / torque about o_0 | mean form σ/2 |",
            "|---|---|---|",
        ]
        for x in fnd.get("point_force_ratio", []):
            lines.append(f"| {x['sigma']} | {x['ratio']:.4f} | {x['mean_form']:.4f} |")
        lines += [
            "",
            f"A pure moment ⊥ z_0 in the bending plane at β = 30° is read as "
            f"{fnd.get('in_plane_moment_read', float('nan')):.3f} of itself by eq. 19 "
            f"(non-twisting mean form: {fnd.get('in_plane_moment_cc_mean', float('nan')):.3f}); "
            "the difference is the backbone's twist.",
            "",
        ]
    return "\n".join(lines)
