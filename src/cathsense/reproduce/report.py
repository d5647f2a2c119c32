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
    return {True: "yes", False: "**no**", None: "not scored"}[p]


def _ours(r: dict[str, Any]) -> str:
    """The max-error cell; a figure that is not scored (not observable) says so."""
    err, scored = r["max_error_pct"], r.get("scored", True)
    if isinstance(err, dict) and isinstance(scored, dict):
        return " / ".join(
            f"u{k}: {_f(v)}" + ("" if scored.get(k, True) else " (not scored)")
            for k, v in err.items()
        )
    return _f(err) + ("" if scored is not False else " (not scored)")


def _met(r: dict[str, Any]) -> str:
    scored = r.get("scored", True)
    skipped = [k for k, v in scored.items() if not v] if isinstance(scored, dict) else []
    note = f" ({', '.join('u' + k for k in skipped)} not scored)" if skipped else ""
    return _verdict(r.get("passed")) + note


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
            "10–60 N·mm, five configurations, the cables held. Scored: the article's contact torque "
            "solved on our rod model with torsion (`rod`), max "
            f"{_f(bm.get('rod_error_pct'))} %. Beside it, on the same data: the linear non-twisting "
            f"mean form (`cc-mean`) {_f(bm.get('cc-mean_error_pct'))} % and eq. 19's bare −ΔM_c "
            f"{_f(bm.get('eq19_error_pct'))} %. A moment with a component along the backbone "
            "twists the NiTi backbone (G·J ≈ 0.75·E·I): the moment is seen in rotated material "
            "frames, the arc leaves its plane and stops being a circle. About the bending axis every "
            "model is exact; the other directions need the rod. The same model, told that the end "
            "disk is held instead (the reference's `joints` hold), matches that hold too "
            f"(`rod-end-disk`, {_f(bm.get('rod-end-disk_error_pct'))} %; its worst case is the "
            "near-torsional bending-plane moment at β = 80°, where |ΔM| is a fifth of the load)."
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
            "the contacted unit's end disk, the cables held. Contact unit identified in "
            f"{_f(r['identified_pct'], 0)} % of cases; units distal of the contact unchanged: "
            f"{r['distal_unchanged']}. Moments about the bending axis are exact for every model; the "
            "45° ones twist the contacted and the proximal units, which the non-twisting models miss. "
            f"By model (max %): {_dirs(r.get('by_model', {}))}."
        )
    if key == "D-force":
        bm = r.get("by_model", {})
        cc = bm.get("cc-mean", {})
        return (
            "Point forces on the contacted unit, in and out of the bending plane, the cables held. "
            "For units 2 and 3 the estimator solves force and point from all proximal units, on the "
            f"rod model: torque about o_(c−1) max {_f(r['torque_error_pct'])} %, point within "
            f"{_f(r['point_error_pct_of_length'])} % of the unit length, force magnitude "
            f"{_f(r['force_error_pct'])} %. The linear non-twisting solve on the same data: torque "
            f"{_f(cc.get('torque_error_pct'))} %, point {_f(cc.get('point_error_pct_of_length'))} %, "
            f"force {_f(cc.get('force_error_pct'))} %. For unit 1 only the article's contact torque "
            f"exists; its error against the true torque is {_f(r['max_error_pct'].get('1'))} % "
            "(the σ/2 effect), and the estimator reports the torque about o_0 as not observable: "
            "that figure is reported, not scored."
        )
    if key == "E":
        cc = r.get("cc-mean_per_phase_pct_full_scale", [])
        return (
            "Motors hold with elastic cables, 0.5 % tension noise through the motor model, model "
            "baseline, a point-force ramp to 60 N·mm in three phases. With the contact point known "
            "(the bench fixture's position) the single unit's torque about o_0 is observable; that "
            "error is scored against full scale, on the rod model (per phase "
            f"{', '.join(_f(x) for x in r.get('per_phase_pct_full_scale', []))} %; the linear "
            f"solve on the same data: {', '.join(_f(x) for x in cc)} %). The article's contact "
            f"torque on the same data errs by up to {_f(r.get('article_error_pct'), 1)} % "
            "(the σ/2 effect)."
        )
    if key == "H":
        return _sentence_h(r)
    if key == "R":
        rod, cc = bm.get("rod", {}), bm.get("cc-mean", {})
        return (
            f"Not in the article: {len(r.get('cases', []))} random contacts on the three-unit "
            "robot (seed " + str(r.get("seed")) + "), every unit bent out of every plane (α "
            "uniform, β 5–60°), pure moments ⊥ z_(c−1) in random directions or point forces at "
            "random σ ∈ [0.2, 1] and angle, 10–60 N·mm, the cables held. It shows the rod-model "
            "estimate away from the cases C and D report. Rod (max %): moment "
            f"{_f(rod.get('moment_error_pct'))}, torque about o_(c−1) "
            f"{_f(rod.get('torque_error_pct'))}, point {_f(rod.get('point_error_pct_of_length'))} "
            f"% of L, force {_f(rod.get('force_error_pct'))}; unit identified in "
            f"{_f(r.get('identified_pct'), 0)} %. The linear non-twisting solve on the same data: "
            f"moment {_f(cc.get('moment_error_pct'))}, torque {_f(cc.get('torque_error_pct'))}, "
            f"point {_f(cc.get('point_error_pct_of_length'))}, force "
            f"{_f(cc.get('force_error_pct'))}. The reference found no equilibrium in "
            f"{r.get('reference_failed', 0)} case(s); they are kept in `cases` with the "
            "reference's message, and not scored. Target: D-moment's 2 %, for every scored case."
        )
    return ""


def _sentence_h(r: dict[str, Any]) -> str:
    from cathsense.reproduce.check_h import describe

    return describe(r)


def render_report(results: dict[str, Any], elapsed_s: float) -> str:
    lines = [
        "# cathsense reproduce: the article's checks against the Cosserat reference",
        "",
        "Every figure compares the fast model or the estimator with the Cosserat-rod reference "
        "simulator. A and B score the constant-curvature model; E scores the linear estimator "
        "(`cc-mean`); C and D score the estimator's hypotheses solved on its rod model with "
        "torsion (`rod`, `cathsense.estimation.rod_model`), a Kirchhoff rod written from "
        "PHYSICS.md that shares no code with the reference (strain unknowns and Newton's method, "
        "no shooting, no shear or extension, the cables lumped into constant material-frame "
        "moments and a torsional stiffening Σ T r²).",
        "",
        "**The hold.** C and D hold each unit's cable lengths, as a position-controlled robot "
        "does (PHYSICS.md §4), on the reference's `tensions` hold (`cathsense.reproduce.holds`). "
        "The reference's `joints` hold holds each end disk's axis instead. Without torsion the two "
        "are the same; with it they are not: in D a 60 N·mm force out of the bending plane moves "
        "the end-disk joint variables by up to 35° at held cable lengths. Scoring a cable-reading "
        "estimator against end-disk-held data would score the hold, not the estimator; the earlier "
        "version of this report did that and read 19–73 % errors as torsion.",
        "",
        "| check | ours (max error %) | article % | target % | met |",
        "|---|---|---|---|---|",
    ]
    for key, r in results.items():
        lines.append(
            f"| {key} | {_ours(r)} | {_f(r.get('article_pct'))} | "
            f"{_f(r.get('target_pct'))} | {_met(r)} |"
        )
    lines += [""]
    if any(r.get("not_scored") for r in results.values()):
        lines += [
            "A figure marked *not scored* is of a quantity the robot cannot observe: it is "
            "reported for the record and counts for nothing in *met*.",
            "",
        ]
    lines += [f"Run time {elapsed_s:.1f} s.", ""]
    for key, r in results.items():
        lines += [f"## {key}", "", _sentence(key, r), ""]
        if r.get("by_direction"):
            model = r.get("model", "cc-mean")
            lines += [f"By load direction ({model}, max error %): " + _dirs(r["by_direction"]), ""]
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
            f"{fnd.get('in_plane_moment_read', float('nan')):.3f} of itself by eq. 19 with the "
            f"cables held (non-twisting mean form: {fnd.get('in_plane_moment_cc_mean', float('nan')):.3f}), "
            f"and as {fnd.get('in_plane_moment_read_end_disk_held', float('nan')):.3f} with the end "
            "disk held: PHYSICS.md §4b's 0.896 is the end-disk hold's figure. With the cables held, "
            "one unit's twist barely changes what its own cables read; it matters through the shape "
            "(out-of-plane moments at large β) and through the proximal units of a multi-unit robot.",
            "",
        ]
    return "\n".join(lines)
