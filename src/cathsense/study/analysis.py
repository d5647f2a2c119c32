"""Analysis of a study folder: descriptive statistics, the paired test, effect size, order
effects, the Fig. 14-style figure and report.md beside the article's figures.

Unit of analysis: the subject. Each subject's value per condition is the mean over
its recorded (non-training) trials; only subjects with both conditions enter the
paired statistics. Differences are d = torque − vibrotactile.

* Descriptives per condition over subjects: mean ± SD (ddof 1), median, IQR
  (75th − 25th percentile, linear interpolation).
* Paired test: Shapiro–Wilk on d (n ≥ 3); p ≥ α → paired t-test, else Wilcoxon
  signed-rank (scipy's defaults), two-sided.
* Effect size: Cohen's d_z = mean(d)/SD(d) with a (1 − α) CI from the noncentral t
  distribution (invert the cdf of t = d_z·√n in its noncentrality).
* Order effects (AB/BA crossover): the period effect, a paired t-test of first-stage
  minus second-stage values over all subjects; and the treatment-by-sequence
  interaction, a Welch t-test of d between the two sequence groups.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, stats

from cathsense.study.store import LOG_FORMATS, RECORDS, check_trial_log, read_records

ALPHA = 0.05
CONDS = ("torque", "vibrotactile")
METRICS = {
    "completion_time_s": ("Completion time", "s"),
    "max_torque_truth_Nmm": ("Max contact torque (truth)", "N·mm"),
    "max_torque_est_Nmm": ("Max contact torque (estimate)", "N·mm"),
}
# PHYSICS.md §6, check F: torque feedback vs vibrotactile, 24 subjects, mean ± SD
ARTICLE = {
    "completion_time_s": {"torque": (75.58, 26.36), "vibrotactile": (41.54, 19.57)},
    "max_torque_truth_Nmm": {"torque": (112.62, 20.42), "vibrotactile": (86.14, 5.01)},
}
ARTICLE_N = 24


def describe(x: np.ndarray) -> dict[str, float]:
    """mean, sd (ddof 1), median, q25, q75, iqr of x (n,); sd is 0 for n = 1."""
    q25, med, q75 = np.percentile(x, [25, 50, 75])
    return {
        "n": int(x.size),
        "mean": float(np.mean(x)),
        "sd": float(np.std(x, ddof=1)) if x.size > 1 else 0.0,
        "median": float(med),
        "q25": float(q25),
        "q75": float(q75),
        "iqr": float(q75 - q25),
    }


def dz_confidence(dz: float, n: int, level: float = 1 - ALPHA) -> tuple[float, float]:
    """CI of Cohen's d_z from the noncentral t distribution (df = n − 1): the
    noncentralities whose cdf at t = d_z·√n is (1 ± level)/2, divided by √n."""
    if dz < 0:
        lo, hi = dz_confidence(-dz, n, level)
        return -hi, -lo
    df = n - 1
    t_obs = dz * math.sqrt(n)

    def f(ncp: float, p: float) -> float:
        return float(stats.nct.cdf(t_obs, df, ncp)) - p

    def root(p: float, direction: float) -> float:
        # the cdf falls as ncp grows; walk from ncp = t_obs until the root is bracketed
        a = t_obs
        step = 1.0 + 0.25 * t_obs
        b = a + direction * step
        while f(b, p) * f(a, p) > 0:
            a, b = b, b + direction * step
        lo, hi = min(a, b), max(a, b)
        return float(optimize.brentq(lambda x: f(x, p), lo, hi, xtol=1e-12))

    return root((1 + level) / 2, -1.0) / math.sqrt(n), root((1 - level) / 2, 1.0) / math.sqrt(n)


def paired_test(a: np.ndarray, b: np.ndarray, alpha: float = ALPHA) -> dict[str, Any]:
    """Shapiro–Wilk on d = a − b, then paired t or Wilcoxon; d_z with its CI."""
    d = a - b
    n = d.size
    out: dict[str, Any] = {"n": int(n), "mean_diff": float(np.mean(d))}
    if n < 3:
        out["test"] = "none (fewer than 3 pairs)"
        return out
    sd = float(np.std(d, ddof=1))
    if sd == 0.0:
        out.update(test="none (all differences equal)", shapiro_p=None)
        return out
    sw = stats.shapiro(d)
    out["shapiro_W"] = float(sw.statistic)
    out["shapiro_p"] = float(sw.pvalue)
    if sw.pvalue >= alpha:
        r = stats.ttest_rel(a, b)
        out.update(test="paired t", statistic=float(r.statistic), p=float(r.pvalue), df=n - 1)
    else:
        w = stats.wilcoxon(a, b)
        out.update(test="Wilcoxon signed-rank", statistic=float(w.statistic), p=float(w.pvalue))
    dz = float(np.mean(d)) / sd
    lo, hi = dz_confidence(dz, n, 1 - alpha)
    out.update(dz=dz, dz_ci=[lo, hi])
    return out


@dataclass(frozen=True)
class StudyData:
    subjects: list[str]
    order: dict[str, list[str]]  # subject -> condition order
    values: dict[str, dict[str, dict[str, float]]]  # metric -> condition -> subject -> mean
    trials: list[dict[str, Any]]
    overrides: list[dict[str, Any]]
    tlx: list[dict[str, Any]]
    repairs: list[dict[str, Any]]
    logs: dict[str, Any] | None = None  # per-trial log check (formats, problems)


def check_logs(folder: Path, recs: list[dict[str, Any]]) -> dict[str, Any]:
    """Every trial record's log: how many per format (MCAP, or JSON Lines in folders from
    before the MCAP switch; "none" for records that name no log) and what is wrong
    (missing file, sha256 differs from the record)."""
    formats = {f: 0 for f in (*LOG_FORMATS, "none")}
    problems: list[str] = []
    for r in recs:
        if r["kind"] != "trial":
            continue
        if not r.get("log"):
            formats["none"] += 1
            continue
        fmt = str(r.get("log_format", "jsonl"))  # folders before the MCAP switch: jsonl
        formats[fmt] = formats.get(fmt, 0) + 1
        if (why := check_trial_log(folder, r)) is not None:
            problems.append(
                f"{r.get('subject')} stage {r.get('stage')} trial {r.get('trial')}: {why}"
            )
    return {"formats": formats, "problems": problems}


def load_data(folder: str | Path) -> StudyData:
    """Records of a study folder, reduced to per-subject means (StoreCorruptError if damaged)."""
    recs = read_records(Path(folder) / RECORDS)
    trials = [r for r in recs if r["kind"] == "trial" and not r["training"]]
    order: dict[str, list[str]] = {}
    for r in recs:
        if r["kind"] == "stage_start":
            order[r["subject"]] = r["order"]
    values: dict[str, dict[str, dict[str, float]]] = {}
    for m in METRICS:
        values[m] = {}
        for cond in CONDS:
            per: dict[str, list[float]] = {}
            for r in trials:
                if r["condition"] == cond:
                    per.setdefault(r["subject"], []).append(float(r[m]))
            values[m][cond] = {s: float(np.mean(v)) for s, v in per.items()}
    both = sorted(
        set(values["completion_time_s"]["torque"])
        & set(values["completion_time_s"]["vibrotactile"])
    )
    return StudyData(
        subjects=both,
        order=order,
        values=values,
        trials=trials,
        overrides=[r for r in recs if r["kind"] == "rest_override"],
        tlx=[r for r in recs if r["kind"] == "tlx"],
        repairs=[r for r in recs if r["kind"] == "repair"],
        logs=check_logs(Path(folder), recs),
    )


def order_effects(data: StudyData, metric: str) -> dict[str, Any]:
    v = data.values[metric]
    first: list[float] = []
    second: list[float] = []
    d_by_seq: dict[str, list[float]] = {c: [] for c in CONDS}
    for s in data.subjects:
        o = data.order.get(s)
        if not o or len(o) != 2:
            continue
        first.append(v[o[0]][s])
        second.append(v[o[1]][s])
        d_by_seq[o[0]].append(v["torque"][s] - v["vibrotactile"][s])
    out: dict[str, Any] = {}
    if len(first) >= 2:
        r = stats.ttest_rel(first, second)
        out["period"] = {
            "mean_first_minus_second": float(np.mean(np.subtract(first, second))),
            "t": float(r.statistic),
            "p": float(r.pvalue),
        }
    g1, g2 = d_by_seq["torque"], d_by_seq["vibrotactile"]
    out["sequence_n"] = {"torque_first": len(g1), "vibrotactile_first": len(g2)}
    if len(g1) >= 2 and len(g2) >= 2:
        w = stats.ttest_ind(g1, g2, equal_var=False)
        out["treatment_by_sequence"] = {
            "mean_diff_torque_first": float(np.mean(g1)),
            "mean_diff_vibrotactile_first": float(np.mean(g2)),
            "welch_t": float(w.statistic),
            "p": float(w.pvalue),
        }
    return out


def analyze(data: StudyData) -> dict[str, Any]:
    """Every statistic of the module docstring, JSON-ready."""
    out: dict[str, Any] = {
        "n_subjects": len(data.subjects),
        "subjects": data.subjects,
        "metrics": {},
    }
    for m in METRICS:
        v = data.values[m]
        a = np.array([v["torque"][s] for s in data.subjects])
        b = np.array([v["vibrotactile"][s] for s in data.subjects])
        entry: dict[str, Any] = {}
        if a.size:
            entry["torque"] = describe(a)
            entry["vibrotactile"] = describe(b)
            entry["paired"] = paired_test(a, b)
            entry["order"] = order_effects(data, m)
        out["metrics"][m] = entry
    free = {c: [bool(r["free_at_end"]) for r in data.trials if r["condition"] == c] for c in CONDS}
    out["free_at_end_rate"] = {c: (float(np.mean(f)) if f else None) for c, f in free.items()}
    timeouts = {
        c: sum(r["ended_by"] == "timeout" for r in data.trials if r["condition"] == c)
        for c in CONDS
    }
    out["timeouts"] = timeouts
    ops: dict[str, int] = {}
    for r in data.trials:
        key = str(r.get("operator", "sim"))
        ops[key] = ops.get(key, 0) + 1
    out["operators"] = ops
    out["logs"] = data.logs
    out["rest_overrides"] = len(data.overrides)
    out["repairs"] = len(data.repairs)
    return out


def figure(data: StudyData, path: Path) -> None:
    """Fig. 14 style: box plots per condition with per-subject paired points and lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = ["completion_time_s", "max_torque_truth_Nmm"]
    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    labels = ["Torque feedback", "Vibrotactile"]
    for ax, m in zip(axes, metrics, strict=True):
        v = data.values[m]
        cols = [[v[c][s] for s in data.subjects] for c in CONDS]
        ax.boxplot(cols, widths=0.5, showfliers=False)
        rng = np.random.default_rng(0)
        jit = rng.uniform(-0.06, 0.06, size=len(data.subjects))
        for k in range(len(data.subjects)):
            ax.plot([1 + jit[k], 2 + jit[k]], [cols[0][k], cols[1][k]], color="0.6", lw=0.7)
        for j in range(2):
            ax.scatter(np.full(len(cols[j]), j + 1) + jit, cols[j], s=14, zorder=3)
        ax.set_xticks([1, 2], labels)
        name, unit = METRICS[m]
        ax.set_ylabel(f"{name} ({unit})")
    fig.suptitle(f"Disengagement, {len(data.subjects)} subjects (per-subject means)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt_p(p: float | None) -> str:
    if p is None:
        return "–"
    return f"{p:.3g}" if p >= 1e-4 else f"{p:.1e}"


def report_md(result: dict[str, Any], figure_name: str) -> str:
    """report.md: our statistics beside the article's (PHYSICS.md §6, check F)."""
    lines = [
        "# Disengagement study: torque feedback vs vibrotactile",
        "",
        f"Subjects with both conditions: {result['n_subjects']} (article: {ARTICLE_N}).",
        "Values: per-subject means over recorded trials; mean ± SD over subjects.",
        "",
        "| metric | condition | article mean ± SD | ours mean ± SD | ours median [IQR] |",
        "|---|---|---|---|---|",
    ]
    for m, (name, unit) in METRICS.items():
        e = result["metrics"].get(m) or {}
        for c in CONDS:
            art = ARTICLE.get(m, {}).get(c)
            a = f"{art[0]:.2f} ± {art[1]:.2f}" if art else "–"
            d = e.get(c)
            ours = f"{d['mean']:.2f} ± {d['sd']:.2f}" if d else "–"
            med = f"{d['median']:.2f} [{d['q25']:.2f}, {d['q75']:.2f}]" if d else "–"
            lines.append(f"| {name} ({unit}) | {c} | {a} | {ours} | {med} |")
    lines += ["", "## Paired tests (d = torque − vibrotactile)", ""]
    lines += [
        "| metric | Shapiro–Wilk p | test | statistic | p | d_z [95 % CI] |",
        "|---|---|---|---|---|---|",
    ]
    for m, (name, _) in METRICS.items():
        pt = (result["metrics"].get(m) or {}).get("paired")
        if not pt:
            continue
        ci = pt.get("dz_ci")
        dz = f"{pt['dz']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "–"
        stat = f"{pt['statistic']:.3g}" if "statistic" in pt else "–"
        lines.append(
            f"| {name} | {_fmt_p(pt.get('shapiro_p'))} | {pt['test']} | {stat} | "
            f"{_fmt_p(pt.get('p'))} | {dz} |"
        )
    lines += ["", "## Order effects", ""]
    for m, (name, _) in METRICS.items():
        oe = (result["metrics"].get(m) or {}).get("order") or {}
        per = oe.get("period")
        tbs = oe.get("treatment_by_sequence")
        txt = f"- {name}: "
        txt += (
            f"period (first − second) {per['mean_first_minus_second']:.3g}, p = {_fmt_p(per['p'])}"
            if per
            else "period: too few subjects"
        )
        txt += (
            f"; treatment × sequence Welch p = {_fmt_p(tbs['p'])}" if tbs else "; sequence: too few"
        )
        lines.append(txt)
    fr = result["free_at_end_rate"]
    lines += [
        "",
        "## Safety and protocol",
        "",
        '- Truly free at "end": '
        + ", ".join(f"{c} {fr[c]:.0%}" if fr[c] is not None else f"{c} –" for c in CONDS),
        f"- Timeouts: {result['timeouts']}",
        f"- Rest overrides recorded: {result['rest_overrides']}; "
        f"store repairs: {result['repairs']}",
        f"- Recorded trials by operator: {result.get('operators', {})}",
        *_log_lines(result.get("logs")),
        "",
        f"![Fig. 14 style]({figure_name})",
        "",
    ]
    return "\n".join(lines)


def _log_lines(logs: dict[str, Any] | None) -> list[str]:
    if not logs:
        return []
    fmts = ", ".join(f"{k} {v}" for k, v in logs["formats"].items() if v)
    lines = [f"- Trial logs: {fmts or 'none'}; problems: {len(logs['problems'])}"]
    lines += [f"  - {p}" for p in logs["problems"]]
    return lines


def run_analysis(folder: str | Path) -> dict[str, Any]:
    """Analyse ``folder``: writes analysis.json, fig14.png and report.md there."""
    folder = Path(folder)
    data = load_data(folder)
    if not data.subjects:
        raise ValueError(f"{folder}: no subject has recorded trials in both conditions")
    result = analyze(data)
    figure(data, folder / "fig14.png")
    (folder / "analysis.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    (folder / "report.md").write_text(report_md(result, "fig14.png"), encoding="utf-8")
    return result
