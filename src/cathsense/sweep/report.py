"""The sweep report: error distributions per factor, identification rate vs torque,
sensitivity ranking, figures (matplotlib, Agg) and report.md / report.json.

Sensitivity of an error to a factor is Spearman's rank correlation between the factor's
magnitude and the error over the cases where the error is defined: monotone, scale-free,
robust to the heavy tails relative errors have. Per-unit model errors enter as their RMS
over the units (one number per case); |·| because a +5 % and a −5 % error should count
alike. Binned medians (quantile bins) show the shape behind each correlation.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cathsense.sweep.store import read_results
from cathsense.util.types import FloatArray

ERRORS = {
    "torque_err_rel": "torque error (relative)",
    "article_torque_err_rel": "article's torque vs true torque (relative)",
    "force_err_rel": "force error (relative)",
    "point_err_mm": "contact point error (mm)",
}
N_BINS = 5
# what the reference held, and what the estimator observed with (the columns "hold" and
# "observation"; results written before they existed were all end-disk, cc or cosserat)
HOLD_TEXT = {
    "cables": "each unit's cable lengths held at q, as a position-controlled robot holds them",
    "end-disk": "each end disk's axis held at q (the simulator's joints hold; it is not "
    "what a robot holds once the backbone twists)",
}
OBSERVATION_TEXT = {
    "cc": "linear, constant curvature",
    "cosserat": "linearised Cosserat rod",
    "rod": "the linear constant-curvature estimate re-solved on the nonlinear rod model "
    "(torsion) of the nominal robot",
}
# model and sensor errors (what a lab gets wrong); the other factors are operating conditions
ERROR_FACTORS = {
    "tension noise (N)",
    "|modulus error| rms",
    "|hole-radius error| rms",
    "|length error| rms",
    "friction mu",
}
# the issue-17 targets, scored on the contact cases with |τ| ≥ TARGET_MIN_TORQUE_NMM
TARGET_MIN_TORQUE_NMM = 10.0
TARGETS = {
    "unit_right": ("contacted unit right", ">=", 0.98),
    "false_contact": ("false contact (of contact-free cases)", "<", 0.005),
    "torque_median": ("torque error median", "<=", 0.02),
    "torque_p90": ("torque error p90", "<=", 0.05),
    "point_p90": ("c ≥ 2 forces: contact position p90, |σ̂ − σ| (of the unit length)", "<=", 0.05),
    "point3d_p90": (
        "c ≥ 2 forces: 3-D point error p90 (of the unit length; unloaded shape)",
        "<=",
        0.05,
    ),
    "force_p90": ("c ≥ 2 forces: force error p90", "<=", 0.05),
}


def factors(res: dict[str, np.ndarray]) -> dict[str, FloatArray]:
    """Per-case magnitude of every sampled factor (name → (n_cases,))."""
    n = sum(1 for c in res if c.startswith("dE_rel_"))

    def rms(prefix: str) -> FloatArray:
        stack = np.stack([res[f"{prefix}_{i}"] for i in range(1, n + 1)])
        return np.sqrt(np.mean(stack**2, axis=0))

    return {
        "tension noise (N)": res["noise_N"],
        "|modulus error| rms": rms("dE_rel"),
        "|hole-radius error| rms": rms("dr_rel"),
        "|length error| rms": rms("dL_rel"),
        "friction mu": res["mu"],
        "contact torque (N·mm)": res["torque_true_Nmm"],
        "contact position sigma": res["sigma_true"],
        "contact unit": res["unit_true"],
        "mean bending beta (deg)": np.mean(
            np.stack([res[f"beta_deg_{i}"] for i in range(1, n + 1)]), axis=0
        ),
    }


def spearman(x: FloatArray, y: FloatArray) -> float:
    """Spearman's ρ over the finite pairs; NaN when either side is constant or < 3 pairs."""
    m = np.isfinite(x) & np.isfinite(y)
    if m.sum() < 3 or np.ptp(x[m]) == 0 or np.ptp(y[m]) == 0:
        return math.nan
    from scipy.stats import spearmanr

    return float(spearmanr(x[m], y[m]).statistic)


def binned(x: FloatArray, y: FloatArray, bins: int = N_BINS) -> list[dict[str, float]]:
    """Quantile bins of x: centre, count, median, p25, p75, mean of y (finite pairs only)."""
    m = np.isfinite(x) & np.isfinite(y)
    x, y = x[m], y[m]
    if x.size == 0:
        return []
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    if edges.size < 2:
        edges = np.array([x.min(), x.max()])
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    out = []
    for b in range(edges.size - 1):
        sel = y[idx == b]
        if sel.size == 0:
            continue
        out.append(
            {
                "x_lo": float(edges[b]),
                "x_hi": float(edges[b + 1]),
                "x_mid": float(np.median(x[idx == b])),
                "count": int(sel.size),
                "median": float(np.median(sel)),
                "p25": float(np.percentile(sel, 25)),
                "p75": float(np.percentile(sel, 75)),
                "mean": float(np.mean(sel)),
            }
        )
    return out


def _setting(res: dict[str, np.ndarray], column: str, missing: str) -> str:
    """The value of a per-sweep text column (values joined if several, ``missing`` if absent)."""
    if column not in res or res[column].size == 0:
        return missing
    return ", ".join(sorted({str(v) for v in res[column]}))


def failure_kinds(messages: np.ndarray) -> dict[str, int]:
    """Failure messages with their numbers replaced by #, counted, most frequent first."""
    counts: dict[str, int] = {}
    for m in messages:
        kind = re.sub(r"[-+]?\d+(\.\d*)?(e[-+]?\d+)?", "#", str(m)) or "(no message)"
        counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _quantiles(v: FloatArray) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"count": 0}
    q = np.percentile(v, [50, 90, 99])
    return {"count": int(v.size), "median": float(q[0]), "p90": float(q[1]), "p99": float(q[2])}


@dataclass(frozen=True)
class Report:
    summary: dict[str, Any]
    sensitivity: list[dict[str, Any]]  # ranked, most harmful first
    identification_vs_torque: list[dict[str, float]]
    figures: list[str]


def analyse(res: dict[str, np.ndarray]) -> Report:
    """Numbers of the report from the results columns (see :func:`read_results`)."""
    ok = res["status"] == "ok"
    n = int(ok.size)
    unit_ok = np.where(ok, res["unit_ok"], np.nan)
    summary: dict[str, Any] = {
        "cases": n,
        "hold": _setting(res, "hold", "end-disk"),
        "observation": _setting(res, "observation", "not recorded"),
        "ok": int(ok.sum()),
        "sim_failed": int((~ok).sum()),
        "failures": failure_kinds(res["message"][~ok]) if "message" in res else {},
        "identification_rate": float(np.nanmean(unit_ok)) if ok.any() else math.nan,
        "observable_rate": float(np.mean(res["observable"][ok] > 0)) if ok.any() else math.nan,
        "friction_applied": bool(np.any(res["mu_applied"] > 0)),
        "errors": {k: _quantiles(res[k][ok]) for k in ERRORS},
        "identification_by_unit": {},
    }
    for u in np.unique(res["unit_true"][ok]).astype(int):
        sel = ok & (res["unit_true"] == u)
        summary["identification_by_unit"][str(u)] = float(np.mean(res["unit_ok"][sel]))
    summary["detection"] = detection(res, ok)
    summary["detection_min_torque"] = detection(
        res,
        (ok & (res["torque_true_Nmm"] >= TARGET_MIN_TORQUE_NMM)) | (ok & (res["unit_true"] == 0)),
    )
    summary["targets"] = targets(res, ok)
    if "baseline" in res:
        summary["baseline"] = _setting(res, "baseline", "model")
    if "friction_uncertain" in res and ok.any():
        wrong = ok & (res["unit_true"] > 0) & (res["unit_ok"] == 0)
        fu = res["friction_uncertain"] > 0
        summary["friction_uncertain_rate"] = float(np.mean(fu[ok]))
        summary["friction_uncertain_of_wrong"] = (
            float(np.mean(fu[wrong])) if wrong.any() else math.nan
        )
    fac = factors(res)
    ok = ok & (res["unit_true"] > 0)  # the ranking is over contact cases
    sens = []
    for name, x in fac.items():
        entry: dict[str, Any] = {"factor": name}
        for err in ("torque_err_rel", "point_err_mm"):
            entry[f"rho_{err}"] = spearman(x[ok], res[err][ok])
        # misidentification as 0/1: a positive ρ means the factor makes it more likely
        entry["rho_misidentified"] = spearman(x[ok], 1.0 - res["unit_ok"][ok])
        sens.append(entry)

    def key(e: dict[str, Any]) -> float:
        vals = [abs(e["rho_torque_err_rel"]), abs(e["rho_misidentified"])]
        vals = [v for v in vals if math.isfinite(v)]
        return -max(vals) if vals else math.inf

    sens.sort(key=key)
    for e in sens:
        e["group"] = "error" if e["factor"] in ERROR_FACTORS else "condition"
    ident = binned(res["torque_true_Nmm"][ok], res["unit_ok"][ok])
    return Report(summary, sens, ident, [])


def detection(res: dict[str, np.ndarray], sel: NDArray[np.bool_]) -> dict[str, Any]:
    """Rates over the selected cases: of the contact cases right, missed (no unit), wrong
    (more distal / more proximal); of the contact-free ones, false contact."""
    ut, ue = res["unit_true"], res["unit_est"]
    con, free = sel & (ut > 0), sel & (ut == 0)
    n_c, n_f = int(con.sum()), int(free.sum())

    def rate(m: NDArray[np.bool_], n: int) -> float:
        return float(m.sum() / n) if n else math.nan

    return {
        "contact_cases": n_c,
        "right": rate(con & (ue == ut), n_c),
        "missed": rate(con & (ue == 0), n_c),
        "wrong_distal": rate(con & (ue > ut), n_c),
        "wrong_proximal": rate(con & (ue > 0) & (ue < ut), n_c),
        "free_cases": n_f,
        "false_contact": rate(free & (ue != 0), n_f),
    }


def targets(res: dict[str, np.ndarray], ok: NDArray[np.bool_]) -> dict[str, Any]:
    """The issue-17 targets: value, target and met, on contact cases with |τ| ≥ 10 N·mm."""
    big = ok & (res["unit_true"] > 0) & (res["torque_true_Nmm"] >= TARGET_MIN_TORQUE_NMM)
    det = detection(res, big | (ok & (res["unit_true"] == 0)))
    tq = res["torque_err_rel"][big]
    tq = tq[np.isfinite(tq)]
    c2 = big & (res["unit_true"] >= 2)
    pt = res["sigma_err"][c2] if "sigma_err" in res else np.array([])
    p3 = res["point_err_rel_L"][c2] if "point_err_rel_L" in res else np.array([])
    fo = res["force_err_rel"][c2]
    pt, p3, fo = pt[np.isfinite(pt)], p3[np.isfinite(p3)], fo[np.isfinite(fo)]

    def pct(v: FloatArray, q: float) -> float:
        return float(np.percentile(v, q)) if v.size else math.nan

    values = {
        "unit_right": det["right"],
        "false_contact": det["false_contact"],
        "torque_median": pct(tq, 50),
        "torque_p90": pct(tq, 90),
        "point_p90": pct(pt, 90),
        "point3d_p90": pct(p3, 90),
        "force_p90": pct(fo, 90),
    }
    counts = {"unit_right": det["contact_cases"], "false_contact": det["free_cases"],
              "torque_median": int(tq.size), "torque_p90": int(tq.size),
              "point_p90": int(pt.size), "point3d_p90": int(p3.size),
              "force_p90": int(fo.size)}  # fmt: skip
    out: dict[str, Any] = {}
    for key, (label, op, goal) in TARGETS.items():
        v = values[key]
        met = math.isfinite(v) and (
            v >= goal if op == ">=" else v < goal if op == "<" else v <= goal
        )
        out[key] = {"label": label, "value": v, "op": op, "target": goal, "met": met,
                    "cases": counts[key]}  # fmt: skip
    return out


def _figures(res: dict[str, np.ndarray], rep: Report, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = res["status"] == "ok"
    names = []
    # 1. error distributions
    fig, axes = plt.subplots(1, len(ERRORS), figsize=(4 * len(ERRORS), 3.2))
    for ax, (col, label) in zip(axes, ERRORS.items(), strict=True):
        v = res[col][ok]
        v = v[np.isfinite(v) & (v > 0)]
        if v.size:
            ax.hist(v, bins=np.geomspace(v.min(), v.max() * 1.0001, 40))
            ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=110)
    plt.close(fig)
    names.append("errors.png")
    # 2. identification rate vs torque, per contact unit
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for u in np.unique(res["unit_true"][ok]).astype(int):
        sel = ok & (res["unit_true"] == u)
        b = binned(res["torque_true_Nmm"][sel], res["unit_ok"][sel])
        ax.plot([e["x_mid"] for e in b], [e["mean"] for e in b], "o-", label=f"unit {u}")
    b = rep.identification_vs_torque
    ax.plot([e["x_mid"] for e in b], [e["mean"] for e in b], "k--", label="all")
    ax.set_xlabel("contact torque (N·mm)")
    ax.set_ylabel("unit identification rate")
    ax.set_ylim(-0.02, 1.02)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "identification_vs_torque.png", dpi=110)
    plt.close(fig)
    names.append("identification_vs_torque.png")
    # 3. torque error per factor (binned median and IQR)
    fac = factors(res)
    cols = 3
    rows = -(-len(fac) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax, (name, x) in zip(axes.flat, fac.items(), strict=False):
        b = binned(x[ok], res["torque_err_rel"][ok])
        if b:
            xm = [e["x_mid"] for e in b]
            ax.fill_between(xm, [e["p25"] for e in b], [e["p75"] for e in b], alpha=0.3)
            ax.plot(xm, [e["median"] for e in b], "o-")
        ax.set_xlabel(name)
        ax.set_ylabel("torque error (rel.)")
    for ax in list(axes.flat)[len(fac) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "error_by_factor.png", dpi=110)
    plt.close(fig)
    names.append("error_by_factor.png")
    # 4. sensitivity ranking
    fig, ax = plt.subplots(figsize=(6, 0.45 * len(rep.sensitivity) + 1))
    labels = [e["factor"] for e in rep.sensitivity][::-1]
    y = np.arange(len(labels))
    for off, col, lab in ((-0.2, "rho_torque_err_rel", "torque error"),
                          (0.2, "rho_misidentified", "misidentified unit")):  # fmt: skip
        vals = [np.nan_to_num(e[col]) for e in rep.sensitivity][::-1]
        ax.barh(y + off, vals, height=0.4, label=lab)
    ax.set_yticks(y, labels)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("Spearman ρ with the factor's magnitude")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "sensitivity.png", dpi=110)
    plt.close(fig)
    names.append("sensitivity.png")
    return names


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.{digits}g}"
    return str(v)


def _esc(text: str) -> str:
    """A table cell: a literal | must not end the cell."""
    return text.replace("|", "\\|")


def _pct(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{100 * v:.3g} %"


def _markdown(rep: Report, title: str, run_info: str) -> str:
    s = rep.summary
    lines = [f"# Robustness sweep: {title}", ""] + ([run_info, ""] if run_info else [])
    hold = s.get("hold", "end-disk")
    obs = s.get("observation", "not recorded")
    lines += [
        f"- reference hold: **{hold}**"
        + (f" ({HOLD_TEXT[hold]})" if hold in HOLD_TEXT else "")
        + f"; observation model: **{obs}**"
        + (f" ({OBSERVATION_TEXT[obs]})" if obs in OBSERVATION_TEXT else ""),
        f"- cases: {s['cases']}, simulated: {s['ok']}, simulator failed: {s['sim_failed']}",
        *(f"  - {count}× {kind}" for kind, count in s.get("failures", {}).items()),
        f"- contacted unit identified: {_fmt(s['identification_rate'])} of simulated cases "
        + "("
        + ", ".join(f"unit {u}: {_fmt(v)}" for u, v in s["identification_by_unit"].items())
        + ")",
        f"- force and point observable: {_fmt(s['observable_rate'])} of simulated cases "
        "(never for unit 1: PHYSICS.md §4b)",
    ]
    if "baseline" in s:
        lines.append(f"- baseline: **{s['baseline']}**")
    for key, head in (("detection", "all torques"), ("detection_min_torque", "|τ| ≥ 10 N·mm")):
        d = s.get(key)
        if d and (d["contact_cases"] or d["free_cases"]):
            lines.append(
                f"- detection ({head}): of {d['contact_cases']} contact cases right "
                f"{_pct(d['right'])}, missed {_pct(d['missed'])}, wrong unit "
                f"{_pct(d['wrong_distal'])} more distal / {_pct(d['wrong_proximal'])} more "
                f"proximal; false contact in {_pct(d['false_contact'])} of "
                f"{d['free_cases']} contact-free cases"
            )
    if "friction_uncertain_of_wrong" in s:
        lines.append(
            f"- a cable sticking at the end (estimate marked friction-uncertain): "
            f"{_pct(s['friction_uncertain_rate'])} of cases, "
            f"{_pct(s['friction_uncertain_of_wrong'])} of the contact cases not right"
        )
    if not s["friction_applied"]:
        lines.append(
            "- friction μ was sampled and recorded but **not applied** (results of a sweep "
            "from before friction acted in the reference)."
        )
    tg = s.get("targets")
    if tg:
        lines += ["", f"## Targets (contact cases with |τ| ≥ {TARGET_MIN_TORQUE_NMM:g} N·mm)", ""]
        lines += ["| target | cases | value | goal | met |", "|---|---|---|---|---|"]
        for t in tg.values():
            lines.append(
                f"| {_esc(t['label'])} | {t['cases']} | {_pct(t['value'])} | {t['op']} "
                f"{_pct(t['target'])} | {'yes' if t['met'] else '**no**'} |"
            )
    lines += ["", "## Error distributions", "", "| error | cases | median | p90 | p99 |"]
    lines.append("|---|---|---|---|---|")
    for col, label in ERRORS.items():
        q = s["errors"][col]
        lines.append(
            f"| {label} | {q['count']} | {_fmt(q.get('median', math.nan))} | "
            f"{_fmt(q.get('p90', math.nan))} | {_fmt(q.get('p99', math.nan))} |"
        )
    lines += [
        "",
        "Errors are defined only where the unit was identified; the torque error only where "
        "the true torque is estimated (force contacts on units ≥ 2, or moment contacts).",
        "",
        "![errors](errors.png)",
        "",
        "## Sensitivity ranking (most harmful first)",
        "",
        "Spearman ρ between each factor's magnitude and the error (positive: larger factor, "
        "larger error; misidentified is 0/1).",
        "",
    ]
    for group, head in (
        ("error", "Model and sensor errors"),
        ("condition", "Operating conditions"),
    ):
        lines += [
            f"**{head}**",
            "",
            "| rank | factor | ρ torque error | ρ misidentified | ρ point error |",
            "|---|---|---|---|---|",
        ]
        ranked = [e for e in rep.sensitivity if e["group"] == group]
        for r, e in enumerate(ranked, start=1):
            lines.append(
                f"| {r} | {_esc(e['factor'])} | {_fmt(e['rho_torque_err_rel'], 2)} | "
                f"{_fmt(e['rho_misidentified'], 2)} | {_fmt(e['rho_point_err_mm'], 2)} |"
            )
        lines.append("")
    lines += ["![sensitivity](sensitivity.png)", "", "![by factor](error_by_factor.png)"]
    lines += ["", "## Unit identification vs contact torque", ""]
    lines += ["| torque (N·mm) | cases | identified |", "|---|---|---|"]
    for b in rep.identification_vs_torque:
        lines.append(f"| {b['x_lo']:.3g}–{b['x_hi']:.3g} | {b['count']} | {b['mean']:.3f} |")
    lines += ["", "![identification](identification_vs_torque.png)", ""]
    return "\n".join(lines)


def write_report(
    results: str | Path, out_dir: str | Path, title: str = "", run_info: str = ""
) -> Report:
    """Analyse results.csv and write report.md, report.json and the figures to out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = read_results(results)
    rep = analyse(res)
    figs = _figures(res, rep, out)
    rep = Report(rep.summary, rep.sensitivity, rep.identification_vs_torque, figs)
    (out / "report.md").write_text(_markdown(rep, title, run_info), encoding="utf-8")
    blob = {
        "summary": rep.summary,
        "sensitivity": rep.sensitivity,
        "identification_vs_torque": rep.identification_vs_torque,
        "figures": figs,
    }
    text = json.dumps(blob, indent=2, default=float).replace("NaN", "null")
    (out / "report.json").write_text(text + "\n", encoding="utf-8")
    return rep
