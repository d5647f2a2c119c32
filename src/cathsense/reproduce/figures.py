"""Figures matching the article's (PNG, matplotlib Agg). Plotting only; no computation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_A(r: dict[str, Any], out: Path) -> Path:
    b = [c["beta_deg"] for c in r["cases"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(b, [c["reference_N"][0] for c in r["cases"]], "o", label="reference (Cosserat)")
    ax.plot(b, [c["model_N"][0] for c in r["cases"]], "-", label="fast model")
    ax.set(xlabel="bending angle β (deg)", ylabel="driving force (N)", title="A: α = 0")
    ax.legend()
    return _save(fig, out / "A_force_vs_beta.png")


def fig_B(r: dict[str, Any], out: Path) -> Path:
    a = [c["alpha_deg"] for c in r["cases"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    for j in range(3):
        ax.plot(a, [c["reference_N"][j] for c in r["cases"]], "o", ms=4, label=f"cable {j + 1} ref")
        ax.plot(a, [c["model_N"][j] for c in r["cases"]], "-", label=f"cable {j + 1} model")
    ax.set(xlabel="bending-plane angle α (deg)", ylabel="driving force (N)", title="B: β = 30°")
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, out / "B_force_vs_alpha.png")


def _est_vs_ref(ax: Any, cases: list[dict[str, Any]], truth: str, keys: dict[str, str]) -> None:
    """Each estimate's component along the reference torque, and its off-axis part (hollow),
    against the reference's magnitude: a rotated estimate shows as a hollow marker above 0."""
    ref_all = [float(np.linalg.norm(c[truth])) for c in cases]
    for n, (label, k) in enumerate(keys.items()):
        pairs = [(np.asarray(c[truth], float), np.asarray(c[k], float)) for c in cases if k in c]
        if not pairs:
            continue
        ref = np.array([float(np.linalg.norm(t)) for t, _ in pairs])
        along = np.array([float(e @ t) / max(float(np.linalg.norm(t)), 1e-30) for t, e in pairs])
        off = np.array([float(np.linalg.norm(e - a * t / max(float(np.linalg.norm(t)), 1e-30)))
                        for (t, e), a in zip(pairs, along, strict=True)])  # fmt: skip
        (line,) = ax.plot(ref, along, "o", ms=4, label=f"{label} (along)")
        ax.plot(ref, off, "o", ms=4, mfc="none", color=line.get_color(),
                label=f"{label} (off-axis)" if n == 0 else None)  # fmt: skip
    lim = max(ref_all) * 1.1 if ref_all else 1.0
    ax.plot([0, lim], [0, lim], "k--", lw=0.8)
    ax.set(xlabel="reference torque (N·mm)", ylabel="estimated torque (N·mm)")
    ax.legend(fontsize=7)


def fig_C(moment: dict[str, Any] | None, force: dict[str, Any] | None, out: Path) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    if moment:
        # the driving forces of the first configuration under its "between" moments
        q0 = moment["cases"][0]["q_deg"]
        ramp = [c for c in moment["cases"] if c["q_deg"] == q0 and c["direction"] == "between"]
        if ramp and "tensions_N" in ramp[0]:
            mags = [0.0] + [float(np.linalg.norm(c["applied_Nmm"])) for c in ramp]
            for j in range(3):
                free = ramp[0]["tensions_free_N"][0][j]
                (ln,) = axes[0].plot(
                    mags, [free] + [c["tensions_N"][0][j] for c in ramp], "o-", ms=3,
                    label=f"cable {j + 1}",
                )  # fmt: skip
                axes[0].axhline(free, color=ln.get_color(), ls=":", lw=0.8)
            axes[0].set(
                title=f"C: driving forces, q = ({q0[0][0]:.0f}°, {q0[0][1]:.0f}°) "
                "(dotted: no contact)",
                xlabel="end-disk moment (N·mm)",
                ylabel="cable tension (N)",
            )
            axes[0].legend(fontsize=7)
        _est_vs_ref(
            axes[1],
            moment["cases"],
            "applied_Nmm",
            {"rod": "rod_Nmm", "cc-mean": "cc-mean_Nmm", "eq. 19": "eq19_Nmm"},
        )
        axes[1].set_title("C-moment")
    if force:
        _est_vs_ref(
            axes[2],
            force["cases"],
            "truth_torque_origin_Nmm",
            {"article's torque (rod)": "rod_article_Nmm"},
        )
        axes[2].set_title("C-force: torque about o_0 not observable")
    return _save(fig, out / "C_contact.png")


def fig_D(moment: dict[str, Any] | None, force: dict[str, Any] | None, out: Path) -> Path:
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    src = moment or force
    if src and "tensions_N" in src["cases"][0]:
        top = max(
            float(np.linalg.norm(c.get("applied_Nmm", c.get("force_N")))) for c in src["cases"]
        )
        for p, unit in enumerate((3, 2, 1)):
            # the largest load of the phase, one direction: every unit's driving force
            # (its largest cable tension) against the moving unit's β, with and without
            cases = [
                c for c in src["cases"]
                if c["unit"] == unit and c.get("direction", "between") == "between"
                and np.isclose(float(np.linalg.norm(c.get("applied_Nmm", c.get("force_N")))), top)
            ]  # fmt: skip
            ax = axes[0, p]
            beta = [c["q_deg"][unit - 1][1] for c in cases]
            for u in range(3):
                (ln,) = ax.plot(beta, [max(c["tensions_N"][u]) for c in cases], "o-", ms=3,
                                label=f"unit {u + 1}")  # fmt: skip
                ax.plot(beta, [max(c["tensions_free_N"][u]) for c in cases], ":",
                        color=ln.get_color())  # fmt: skip
            ax.set(
                title=f"D{p + 1}: contact on unit {unit}, {top:.0f} N·mm (dotted: none)",
                xlabel=f"β of unit {unit} (deg)",
                ylabel="driving force (N)",
            )
            ax.legend(fontsize=7)
    if moment:
        _est_vs_ref(
            axes[1, 0],
            moment["cases"],
            "applied_Nmm",
            {"rod": "rod_Nmm", "cc-mean": "cc-mean_Nmm", "eq. 19": "eq19_Nmm"},
        )
        axes[1, 0].set_title("D-moment")
    if force:
        obs = [c for c in force["cases"] if c["unit"] >= 2]
        _est_vs_ref(
            axes[1, 1],
            obs,
            "truth_torque_origin_Nmm",
            {"rod": "rod_torque_origin_Nmm", "cc-mean": "cc-mean_torque_origin_Nmm"},
        )
        axes[1, 1].set_title("D-force: torque about o_(c−1), c ≥ 2")
        axes[1, 2].plot(
            [c["sigma"] for c in obs],
            [c["sigma"] + c.get("rod_point_error_pct", 0) / 100 for c in obs],
            "o",
        )
        axes[1, 2].set(
            title="D-force: contact point (|error| shown above truth)",
            xlabel="true σ",
            ylabel="σ + |error|",
        )
    return _save(fig, out / "D_three_units.png")


def fig_E(r: dict[str, Any], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    for n, ph in enumerate(r["cases"]):
        truth = [float(np.linalg.norm(x["truth_torque_origin_Nmm"])) for x in ph["rows"]]
        est = [float(np.linalg.norm(x["known_point_Nmm"])) for x in ph["rows"]]
        art = [float(np.linalg.norm(x["article_Nmm"])) for x in ph["rows"]]
        ax.plot(truth, est, "o-", ms=3, label=f"phase {n + 1} estimate")
        ax.plot(truth, art, "x:", ms=3, label=f"phase {n + 1} article's torque")
    ax.plot([0, 62], [0, 62], "k--", lw=0.8)
    ax.set(
        xlabel="reference torque about o_0 (N·mm)",
        ylabel="estimate (N·mm)",
        title="E: bench in simulation",
    )
    ax.legend(fontsize=7)
    return _save(fig, out / "E_bench.png")


def write_figures(results: dict[str, Any], out: Path) -> list[Path]:
    paths = []
    if "A" in results:
        paths.append(fig_A(results["A"], out))
    if "B" in results:
        paths.append(fig_B(results["B"], out))
    if "C-moment" in results or "C-force" in results:
        paths.append(fig_C(results.get("C-moment"), results.get("C-force"), out))
    if "D-moment" in results or "D-force" in results:
        paths.append(fig_D(results.get("D-moment"), results.get("D-force"), out))
    if "E" in results:
        paths.append(fig_E(results["E"], out))
    return paths
