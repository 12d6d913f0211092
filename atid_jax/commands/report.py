"""``report``: run every study of MODEL.md §6 and write docs/REPORT.md with its figures.

    python -m atid_jax report --out docs            # default size (configs/report.toml)
    python -m atid_jax report --out /tmp/r --scale 0.25 --studies screw_clearance

Every number in the text is formatted from the results of this run (nothing is typed in by
hand), so the text cannot disagree with the figures beside it. The results are also written
as JSON (figures/report_results.json) and one CSV per study.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..files import write_json_atomic, write_text_atomic
from ._common import add_config_args
from ._report_settings import (  # noqa: F401  (re-exported: the settings belong to `report`)
    REPORT_TABLES,
    AssumptionsTable,
    ConditionsTable,
    ReportTable,
    RoutingTable,
    Settings,
    SolverCheckTable,
    read_report_config,
    report_schema,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="run the seven studies of MODEL.md §6 and write REPORT.md with figures",
        description=(
            "Run the model comparison and the six sensitivity sweeps (and the sensitivity to the "
            "assumed parameters), write OUT/REPORT.md, OUT/figures/*.png, a JSON of every result "
            "and a CSV per study. Sizes come from configs/report.toml."
        ),
    )
    add_config_args(p)
    p.add_argument("--out", default="docs", metavar="DIR", help="output folder (default: docs)")
    p.add_argument(
        "--report-config",
        default=None,
        metavar="TOML",
        help="report sizes and settings (default: configs/report.toml)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="multiply seeds and record length by this (e.g. 0.25 for a quick look)",
    )
    p.add_argument(
        "--seeds", type=int, default=None, help="road seeds per value (overrides the report config)"
    )
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per seed")
    p.add_argument(
        "--studies",
        default=None,
        metavar="A,B,...",
        help="comma-separated subset of the studies (default: all of the report config)",
    )
    p.add_argument("--workers", type=int, default=None, help="threads running chunks")
    p.add_argument("--no-assumptions", action="store_true", help="skip the assumed-parameter sweeps")
    p.add_argument("--no-solver-check", action="store_true", help="skip the solver cross-check")
    p.add_argument("--no-conditions", action="store_true",
                   help="skip the operating-conditions section (road classes and speeds)")
    p.add_argument("--no-routing", action="store_true",
                   help="skip the motor-path section (parallel vs screw routing)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)




# --------------------------------------------------------------------------- formatting
def _f(x, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}f}"


def _g(x) -> str:
    if x == 0:
        return "0"
    return f"{x:.3g}"


def _ci(e, digits: int = 3) -> str:
    return f"{_f(e.mean, digits)} [{_f(e.ci95[0], digits)}, {_f(e.ci95[1], digits)}]"


def _pct(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:+.1f} %"


def _paired(per_seed_a: np.ndarray, per_seed_b: np.ndarray):
    """Mean and 95 % CI of the per-seed difference a - b (`metrics.paired`)."""
    from ..metrics import paired

    return paired(per_seed_a, per_seed_b)


# --------------------------------------------------------------------------- sections
def _comparison_section(comp, figs: dict[str, str]) -> tuple[list[str], dict]:
    import equinox as eqx

    from ..comfort import exact_wk_rms
    from ..plots import MODEL_NAMES

    lines = ["## Study 1 — linear vs SF vs PF, passive TID (r = 0) and ATID (r = 300 kg)", ""]
    lines += [f"![characteristics]({figs['characteristics']})", "", f"![measures]({figs['bars']})", ""]
    keys = ("rms_body_acc_m_s2", "rms_tire_load_N", "rms_suspension_travel_m", "rms_power_W", "peak_power_W",
            "wk_rms_body_acc_m_s2", "vdv_body_acc_m_s1_75", "contact_loss_share")
    head = (
        "| model | r (kg) | RMS body acc. (m/s²) | RMS tyre load (N) | RMS travel (mm) | RMS power (W) "
        "| peak power (W) | Wk RMS body acc. (m/s²) | VDV (m/s^1.75) | contact loss (% of time) |"
    )
    lines += [head, "|" + " --- |" * 10]
    for m in comp.models:
        est = comp.estimates(m)
        for i, r in enumerate(comp.r_values):
            cells = [MODEL_NAMES[m], _g(r)]
            for k in keys:
                e = est[k][i]
                if k == "rms_suspension_travel_m":
                    cells.append(f"{_f(1e3 * e.mean, 2)} ± {_f(1e3 * (e.ci95[1] - e.mean), 2)}")
                elif k == "contact_loss_share":
                    cells.append(f"{_f(100 * e.mean, 2)} ± {_f(100 * (e.ci95[1] - e.mean), 2)}")
                else:
                    digits = 3 if k in ("rms_body_acc_m_s2", "wk_rms_body_acc_m_s2", "vdv_body_acc_m_s1_75") else 1
                    cells.append(f"{_f(e.mean, digits)} ± {_f(e.ci95[1] - e.mean, digits)}")
            lines.append("| " + " | ".join(cells) + " |")
    for i, r in enumerate(comp.r_values):
        ex = comp.exact_rms[i]
        wk = float(exact_wk_rms(eqx.tree_at(lambda q: q.control.r_kg, comp.params, float(r))))
        lines.append(
            f"| linear, exact (H2) | {_g(r)} | {_f(ex['rms_body_acc_m_s2'], 3)} "
            f"| {_f(ex['rms_tire_load_N'], 1)} "
            f"| {_f(1e3 * ex['rms_suspension_travel_m'], 2)} | {_f(ex['rms_power_W'], 1)} | — "
            f"| {_f(wk, 3)} | — | — |"
        )
    lines += [
        "",
        "Means ± half-widths of Student-t 95 % intervals over the seeds; the exact row is the "
        "linear model's stationary solution (no peak exists for a Gaussian process). Wk RMS, VDV "
        "(over the record after the transient) and the share of time the tyre would leave the road: "
        "ISO 2631-1, docs/comfort.md; VDV and contact loss exist only in the time domain.",
        "",
    ]
    facts: dict = {}
    for i, r in enumerate(comp.r_values):
        parts = []
        for m in comp.models:
            if m == "linear":
                continue
            rat = comp.ratio(m)
            rb, rt = rat["rms_body_acc_m_s2"][i], rat["rms_tire_load_N"][i]
            facts[f"{m}_r{r:g}"] = {
                "body": rb.mean,
                "body_ci95": list(rb.ci95),
                "tyre": rt.mean,
                "tyre_ci95": list(rt.ci95),
            }
            parts.append(f"{m.upper()} / linear = {_ci(rb)} (body acceleration) and {_ci(rt)} (tyre load)")
        lines.append(f"- r = {_g(r)} kg: " + "; ".join(parts) + ".")
    if 0.0 in comp.r_values and len(comp.r_values) > 1:
        i0 = int(np.flatnonzero(comp.r_values == 0.0)[0])
        for i, r in enumerate(comp.r_values):
            if r == 0:
                continue
            parts = []
            for m in comp.models:
                a = comp.metrics[m]["rms_body_acc_m_s2"]
                red = 1.0 - a[i] / a[i0]
                from ..metrics import estimate

                e = estimate(red)
                parts.append(
                    f"{m.upper()} {_f(100 * e.mean, 1)} % [{_f(100 * e.ci95[0], 1)}, "
                    f"{_f(100 * e.ci95[1], 1)}]"
                )
                facts[f"{m}_reduction_r{r:g}"] = [e.mean, *e.ci95]
            lines.append(
                f"- The ATID (r = {_g(r)} kg) lowers the RMS body acceleration of the passive TID "
                "by: " + "; ".join(parts) + " (paired per seed)."
            )
            ex0, ex1 = comp.exact_rms[i0]["rms_body_acc_m_s2"], comp.exact_rms[i]["rms_body_acc_m_s2"]
            lines.append(f"  Exact linear value: {_f(100 * (1 - ex1 / ex0), 1)} %.")
            pw = []
            for m in comp.models:
                e = comp.estimates(m)
                pw.append(
                    f"{m.upper()} peak {_f(e['peak_power_W'][i].mean, 0)} W, RMS "
                    f"{_f(e['rms_power_W'][i].mean, 1)} W"
                )
            lines.append(
                f"- Actuator power of the ATID (r = {_g(r)} kg): "
                + "; ".join(pw)
                + f" (exact linear RMS {_f(comp.exact_rms[i]['rms_power_W'], 1)} W)."
            )
    if "linear" in comp.models:
        lines += _linear_check(comp, facts)
    lines.append("")
    return lines, facts


def _linear_check(comp, facts: dict) -> list[str]:
    """How well the H1 estimate of the time-domain linear model reproduces the exact gains."""
    import equinox as eqx

    from .. import frf as frf_mod

    parts = []
    for i, r in enumerate(comp.r_values):
        est = comp.frf["linear"].select(i)
        pr = eqx.tree_at(lambda q: q.control.r_kg, comp.params, float(r))
        _, ex = frf_mod.exact(pr, est.f_hz)
        sel = est.f_hz >= 0.3
        for key, word in (("body_acc_m_s2", "body acceleration"), ("tire_load_N", "tyre load")):
            rel = np.abs(est.gain[key][sel] / ex[key][sel] - 1.0)
            inside = float(np.mean(frf_mod.within_band(est, ex, key)))
            g, f = _peak(est, key)
            m = (est.f_hz >= 0.5) & (est.f_hz <= 3.0)
            g_ex = float(np.max(ex[key][m]))
            facts[f"linear_h1_r{r:g}_{key}"] = {
                "median_rel_err": float(np.median(rel)),
                "inside_band": inside,
                "peak": g,
                "peak_exact": g_ex,
            }
            parts.append(
                f"{word} at r = {_g(r)} kg: median |error| {_f(100 * float(np.median(rel)), 1)} % "
                f"(0.3–20 Hz), exact inside the band at {_f(100 * inside, 0)} % of the frequencies, "
                f"body-mode peak {_f(g, 1)} vs exact {_f(g_ex, 1)} ({_pct(g / g_ex - 1)})"
            )
    return [
        "- Check of the characteristics: the H1 estimate of the time-domain linear model against its exact "
        "gains — " + "; ".join(parts) + "."
    ]


def _study_section(study, res, figs: dict[str, str], p) -> tuple[list[str], dict]:
    from ..studies import RATIO_METRICS

    ref = "linear" if res.reference_model == "linear" else "SF"
    lines = [
        f"## Study {study.number} — {study.title.lower()} `{study.param}` ({study.model.upper()} / {ref})",
        "",
    ]
    lines += [f"![ratio]({figs['ratio']})", "", f"![characteristics]({figs['characteristics']})", ""]
    ratio = res.ratio()
    lines += [
        f"| {study.symbol} ({study.unit}) | RMS body acc. ratio [95 % CI] "
        f"| RMS tyre load ratio [95 % CI] | {study.model.upper()} RMS body acc. (m/s²) "
        f"| {study.model.upper()} RMS / peak power (W) |",
        "| --- | --- | --- | --- | --- |",
    ]
    mets = res.estimates("model")
    for i, v in enumerate(res.values):
        mark = " (listed)" if any(v == c for c in study.characteristic_values) else ""
        lines.append(
            f"| {_g(v)}{mark} | {_ci(ratio['rms_body_acc_m_s2'][i])} | {_ci(ratio['rms_tire_load_N'][i])} "
            f"| {_f(mets['rms_body_acc_m_s2'][i].mean, 3)} "
            f"| {_f(mets['rms_power_W'][i].mean, 1)} / {_f(mets['peak_power_W'][i].mean, 0)} |"
        )
    lines.append("")
    rps = res.ratio_per_seed
    i0 = int(np.argmin(res.values))
    imax = int(np.argmax(res.values))
    cfg_value = float(_getter_value(p, study.param))
    i_nom = int(np.argmin([abs(c - cfg_value) for c in study.characteristic_values]))
    v_nom = study.characteristic_values[i_nom]
    j_nom = res.index_of(v_nom)
    facts = {"values": res.values.tolist(), "nominal_value": v_nom, "config_value": cfg_value}
    listed = ", ".join(
        f"{_g(v)} {study.unit}: {_ci(ratio['rms_body_acc_m_s2'][res.index_of(v)])} / "
        f"{_ci(ratio['rms_tire_load_N'][res.index_of(v)])}"
        for v in study.characteristic_values
    )
    lines.append(
        f"- Ratios (body acceleration / tyre load) at the listed values of {study.symbol}: {listed}."
    )
    for k, word in zip(RATIO_METRICS, ("body acceleration", "tyre load"), strict=True):
        d_nom = _paired(rps[k][j_nom], rps[k][i0])
        d_max = _paired(rps[k][imax], rps[k][i0])
        facts[k] = {
            "ratio": [e.mean for e in ratio[k]],
            "ci95": [list(e.ci95) for e in ratio[k]],
            "effect_nominal": d_nom.mean,
            "effect_nominal_ci95": list(d_nom.ci95),
            "effect_max": d_max.mean,
            "effect_max_ci95": list(d_max.ci95),
        }
        lines.append(
            f"- {word.capitalize()} ratio: from {study.symbol} = {_g(res.values[i0])} to {_g(v_nom)} "
            f"{study.unit} (the listed value nearest the config's {_g(cfg_value)}) it changes by "
            f"{_dci(d_nom.mean, d_nom.ci95)}; from {_g(res.values[i0])} to {_g(res.values[imax])} "
            f"{study.unit} by {_dci(d_max.mean, d_max.ci95)} (paired per seed)."
        )
    lines += _characteristic_facts(study, res, facts)
    if res.failures:
        lines.append(f"- **Solver failures** ({len(res.failures)}): " + " / ".join(res.failures))
    lines.append("")
    return lines, facts


def _peak(est, key: str, band=(0.5, 3.0)) -> tuple[float, float]:
    """(peak gain, its frequency) of one H1 estimate within `band` (the body mode)."""
    m = (est.f_hz >= band[0]) & (est.f_hz <= band[1])
    g = np.asarray(est.gain[key])[m]
    if g.size == 0 or not np.any(np.isfinite(g)):
        return float("nan"), float("nan")
    i = int(np.nanargmax(g))
    return float(g[i]), float(est.f_hz[m][i])


def _characteristic_facts(study, res, facts) -> list[str]:
    """Body-mode peak of the characteristics at the listed values, and the reference's."""
    from .. import frf as frf_mod

    out = []
    ref = res.reference_frf.select(0)
    _, ex = frf_mod.exact(res.params, ref.f_hz)
    for key, word in (("body_acc_m_s2", "body-acceleration"), ("tire_load_N", "tyre-load")):
        parts = []
        peaks = {}
        for v in study.characteristic_values:
            g, f = _peak(res.frf.select(res.index_of(v)), key)
            peaks[repr(v)] = [g, f]
            parts.append(f"{_f(g, 1)} at {_f(f, 1)} Hz ({study.symbol} = {_g(v)})")
        g_r, f_r = _peak(ref, key)
        m = (ref.f_hz >= 0.5) & (ref.f_hz <= 3.0)
        i_ex = int(np.argmax(ex[key][m]))
        facts[f"peak_{key}"] = {
            "model": peaks,
            "reference": [g_r, f_r],
            "exact": [float(ex[key][m][i_ex]), float(ref.f_hz[m][i_ex])],
        }
        out.append(
            f"- Body-mode peak of the {word} characteristic (H1, 0.5–3 Hz): "
            + "; ".join(parts)
            + f"; reference {res.reference_model.upper()} {_f(g_r, 1)} at {_f(f_r, 1)} Hz"
            + (
                f", exact linear {_f(float(ex[key][m][i_ex]), 1)} at {_f(float(ref.f_hz[m][i_ex]), 1)} Hz"
                if res.reference_model == "linear"
                else ""
            )
            + "."
        )
    if study.zoom_hz:
        j = int(np.argmin(np.abs(ref.f_hz - 1.5)))
        vals = ", ".join(
            f"{_f(float(res.frf.select(res.index_of(v)).gain['body_acc_m_s2'][j]), 2)} "
            f"({study.symbol} = {_g(v)})"
            for v in study.characteristic_values
        )
        out.append(
            f"- Magnified view: the body-acceleration gain at {_f(float(ref.f_hz[j]), 1)} Hz is "
            f"{vals}; "
            f"exact linear {_f(float(ex['body_acc_m_s2'][j]), 2)}."
        )
    return out


def _getter_value(p, param: str):
    sec, name = param.split(".")
    return getattr(getattr(p, sec), name)


def _d(x) -> str:
    """A change of a ratio: 4 decimals, or 2 significant digits when tiny."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:+.4f}" if abs(x) >= 1e-3 or x == 0 else f"{x:+.1e}"


def _dci(mean, ci) -> str:
    return f"{_d(mean)} [{_d(ci[0])}, {_d(ci[1])}]"


def _resolved(ci) -> bool:
    return all(math.isfinite(c) for c in ci) and (ci[0] > 0 or ci[1] < 0)


NEGLIGIBLE = 0.005  # a change of a ratio below this (0.5 %) is called negligible


def _summary(comp_facts: dict | None, study_facts: dict, asm_facts: dict | None, studies: dict) -> list[str]:
    """The headline findings, each sentence formatted from the results."""
    lines = ["## Findings in brief", ""]
    if comp_facts:
        for r in (300, 0):
            parts = []
            for m in ("sf", "pf"):
                f = comp_facts.get(f"{m}_r{r:g}")
                if f:
                    parts.append(
                        f"the {m.upper()} actuator raises the RMS body acceleration by "
                        f"{_pct(f['body'] - 1)} [{_pct(f['body_ci95'][0] - 1)}, "
                        f"{_pct(f['body_ci95'][1] - 1)}] "
                        f"and the RMS tyre load by {_pct(f['tyre'] - 1)}"
                    )
            if parts:
                what = "ATID (r = 300 kg)" if r else "passive TID (r = 0)"
                lines.append(
                    f"- Against the ideal inerter, for the {what} with every nonlinearity at its "
                    f"paper value: " + "; ".join(parts) + "."
                )
        red = [(m, comp_facts.get(f"{m}_reduction_r300")) for m in ("linear", "sf", "pf")]
        red = [(m, v) for m, v in red if v]
        if red:
            lines.append(
                "- The active compensation (r = 300 kg) lowers the RMS body acceleration of the passive "
                "TID by "
                + ", ".join(
                    f"{_f(100 * v[0], 1)} % ({m.upper() if m != 'linear' else 'linear'})" for m, v in red
                )
                + "."
            )
    rows = [(studies[k], f) for k, f in study_facts.items()]
    if rows:

        def eff(r, which, key="rms_body_acc_m_s2"):
            x = r[1][key][which]
            return abs(x) if math.isfinite(x) else -1.0

        ranked = sorted(rows, key=lambda r: -eff(r, "effect_nominal"))
        top = ranked[0]
        b = top[1]["rms_body_acc_m_s2"]
        text = (
            f"- The dominant nonlinearity is the {top[0].title.lower()}: going from 0 to its paper value "
            f"({_g(top[1]['nominal_value'])} {top[0].unit}) changes the body-acceleration ratio by "
            f"{_dci(b['effect_nominal'], b['effect_nominal_ci95'])}"
        )
        if not _resolved(b["effect_nominal_ci95"]):
            text += " — not resolved by this Monte-Carlo size (the interval contains 0)"
        elif len(ranked) > 1 and eff(ranked[1], "effect_nominal") > 0:
            nxt = ranked[1]
            text += (
                f", {eff(top, 'effect_nominal') / eff(nxt, 'effect_nominal'):.1f} times the next, the "
                f"{nxt[0].title.lower()} ({_d(nxt[1]['rms_body_acc_m_s2']['effect_nominal'])})"
            )
        lines.append(text + ".")
        ranked_max = sorted(rows, key=lambda r: -eff(r, "effect_max"))
        top = ranked_max[0]
        b = top[1]["rms_body_acc_m_s2"]
        lines.append(
            f"- Over the swept ranges the largest effect is the {top[0].title.lower()}: up to "
            f"{_g(max(top[1]['values']))} {top[0].unit} it changes the body-acceleration ratio by "
            f"{_dci(b['effect_max'], b['effect_max_ci95'])}"
            + ("" if _resolved(b["effect_max_ci95"]) else " (not resolved: the interval contains 0)")
            + "."
        )

        def within(r, which):
            """Both measures' whole 95 % interval inside +-NEGLIGIBLE."""
            cis = [r[1][k][which + "_ci95"] for k in ("rms_body_acc_m_s2", "rms_tire_load_N")]
            return all(math.isfinite(c) and abs(c) < NEGLIGIBLE for ci in cis for c in ci)

        small = [r for r in rows if within(r, "effect_nominal")]
        if small:
            lines.append(
                f"- Negligible at the paper's values (the 95 % intervals of both changes within "
                f"±{NEGLIGIBLE:g}): "
                + ", ".join(
                    f"{r[0].title.lower()} ({_d(r[1]['rms_body_acc_m_s2']['effect_nominal'])})" for r in small
                )
                + "."
            )
        flat = [r for r in rows if within(r, "effect_max")]
        if flat:
            lines.append(
                "- Negligible over the whole swept range: "
                + ", ".join(
                    f"{r[0].title.lower()} (up to {_g(max(r[1]['values']))} {r[0].unit}: "
                    f"{_d(r[1]['rms_body_acc_m_s2']['effect_max'])})"
                    for r in flat
                )
                + "."
            )
    if asm_facts:
        worst = max(asm_facts.items(), key=lambda kv: max(kv[1].values()))
        lines.append(
            f"- The assumed parameters of MODEL.md §3 move the ratios little: at most "
            f"{_d(max(worst[1].values()))} (`{worst[0]}`) over the ranges tried."
        )
    lines.append("")
    return lines


def _dominance(study_facts: dict, studies: dict) -> list[str]:
    rows = [(studies[key], f) for key, f in study_facts.items()]
    if not rows:
        return []
    lines = [
        "## Which nonlinearity dominates",
        "",
        "Change of the ratio when one nonlinearity goes from 0 to its paper value (the listed value "
        "nearest Table 2) and to the top of its range, the other nonlinearities staying at their paper "
        "values; mean [95 % CI] of the per-seed change (screw studies: SF / linear; gear studies: PF / SF).",
        "",
        "| study | parameter | paper value | Δ body-acc. ratio (paper) | Δ tyre-load ratio (paper) "
        "| top of range | Δ body-acc. ratio (top) | Δ tyre-load ratio (top) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for st, f in rows:
        b, t = f["rms_body_acc_m_s2"], f["rms_tire_load_N"]
        lines.append(
            f"| {st.number} | {st.title.lower()} `{st.param}` | {_g(f['nominal_value'])} {st.unit} "
            f"| {_dci(b['effect_nominal'], b['effect_nominal_ci95'])} "
            f"| {_dci(t['effect_nominal'], t['effect_nominal_ci95'])} "
            f"| {_g(max(f['values']))} {st.unit} "
            f"| {_dci(b['effect_max'], b['effect_max_ci95'])} "
            f"| {_dci(t['effect_max'], t['effect_max_ci95'])} |"
        )
    lines.append("")
    cases = (("at the paper's values", "effect_nominal"), ("over the swept ranges", "effect_max"))
    measures = (("rms_body_acc_m_s2", "RMS body acceleration"), ("rms_tire_load_N", "RMS tyre load"))
    for label, which in cases:
        for key, word in measures:

            def size(r, key=key, which=which):
                x = r[1][key][which]
                return abs(x) if math.isfinite(x) else -1.0

            ranked = sorted(rows, key=lambda r: -size(r))
            top, second = ranked[0], (ranked[1] if len(ranked) > 1 else None)
            e_top = top[1][key]
            text = (
                f"- {label.capitalize()}, the largest change of the {word} ratio comes from the "
                f"{top[0].title.lower()}: {_dci(e_top[which], e_top[which + '_ci95'])}"
            )
            if not _resolved(e_top[which + "_ci95"]):
                text += " — not resolved by this Monte-Carlo size (the interval contains 0)"
            elif second is not None and math.isfinite(second[1][key][which]) and second[1][key][which] != 0:
                fac = abs(e_top[which]) / abs(second[1][key][which])
                text += (
                    f", {fac:.1f} times the next one, the {second[0].title.lower()} "
                    f"({_d(second[1][key][which])})"
                )
            lines.append(text + ".")
        order = ", ".join(
            f"{r[0].title.lower()} {_d(r[1]['rms_body_acc_m_s2'][which])}"
            for r in sorted(
                rows,
                key=lambda r: (
                    -abs(r[1]["rms_body_acc_m_s2"][which])
                    if math.isfinite(r[1]["rms_body_acc_m_s2"][which])
                    else 1.0
                ),
            )
        )
        lines.append(f"  Order of the body-acceleration changes {label}: {order}.")
    lines.append("")
    return lines


def _default_index(res) -> int:
    """Index of the swept value equal (or nearest) to the config's value of the parameter."""
    return res.index_of(float(_getter_value(res.params, res.param)))


def _assumption_section(results: list, figs: dict[str, str]) -> tuple[list[str], dict]:
    if not results:
        return [], {}
    lines = [
        "## Dependence on the assumed parameters (MODEL.md §3)",
        "",
        "Each [assumed] parameter swept over three values around its default, the others at "
        "their defaults; ratios as in the studies (SF / linear for screw and smoothing "
        "parameters, PF / SF for mesh parameters), and their paired per-seed change from the "
        "default value.",
        "",
        f"![assumptions]({figs['assumptions']})",
        "",
        "| parameter | value | RMS body acc. ratio [95 % CI] | Δ from default | "
        "RMS tyre load ratio [95 % CI] | Δ from default |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    spans = []
    facts = {}
    for res in results:
        ratio, rps = res.ratio(), res.ratio_per_seed
        i_def = _default_index(res)
        worst = {}
        for i, v in enumerate(res.values):
            cells = [f"`{res.param}` ({res.model.upper()})", _g(v) + (" (default)" if i == i_def else "")]
            for k in ("rms_body_acc_m_s2", "rms_tire_load_N"):
                d = _paired(rps[k][i], rps[k][i_def])
                cells += [_ci(ratio[k][i]), "—" if i == i_def else _dci(d.mean, d.ci95)]
                if i != i_def and math.isfinite(d.mean):
                    worst[k] = max(worst.get(k, 0.0), abs(d.mean))
            lines.append("| " + " | ".join(cells) + " |")
        facts[res.param] = {k: worst.get(k, float("nan")) for k in ("rms_body_acc_m_s2", "rms_tire_load_N")}
        spans.append(
            (res, worst.get("rms_body_acc_m_s2", float("nan")), worst.get("rms_tire_load_N", float("nan")))
        )
    lines.append("")
    spans.sort(key=lambda s: -max(s[1], s[2]))
    for res, sb, st in spans:
        lines.append(
            f"- `{res.param}` over {_g(res.values.min())}–{_g(res.values.max())}: the ratios move "
            f"by at most {_d(sb)} (body acceleration) and {_d(st)} (tyre load) from their "
            "values at the default."
        )
    lines.append("")
    return lines, facts


def _assumptions_figure(results: list):
    from matplotlib.figure import Figure

    from ..plots import LABELS
    from ..studies import RATIO_METRICS

    n = len(results)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols, 3.4 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax, res in zip(axes, results, strict=False):
        rps = res.ratio_per_seed
        i_def = _default_index(res)
        for k, color, dx in zip(RATIO_METRICS, ("tab:blue", "tab:orange"), (0.97, 1.03), strict=True):
            ds = [_paired(rps[k][i], rps[k][i_def]) for i in range(len(res.values))]
            m = np.array([d.mean if i != i_def else 0.0 for i, d in enumerate(ds)])
            lo = np.array([d.ci95[0] if i != i_def else 0.0 for i, d in enumerate(ds)])
            hi = np.array([d.ci95[1] if i != i_def else 0.0 for i, d in enumerate(ds)])
            ax.errorbar(
                res.values * dx,
                m,
                yerr=[m - lo, hi - m],
                fmt="o-",
                color=color,
                capsize=3,
                label=LABELS[k].replace("RMS ", ""),
            )
        ax.set_xscale("log")
        ax.set_xticks(res.values, [_g(v) for v in res.values])
        ax.minorticks_off()
        ax.axhline(0.0, color="k", lw=0.8, ls=":")
        ax.set_xlabel(res.param, fontsize=9)
        ref = "linear" if res.reference_model == "linear" else "SF"
        ax.set_ylabel(f"Δ ratio {res.model.upper()} / {ref} from default", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(
        "Change of the ratios with the assumed parameters (paired per seed, 95 % CI; "
        f"{len(results[0].seeds)} seeds)"
    )
    return fig


def _solver_check(settings: Settings) -> tuple[list[str], dict]:
    import equinox as eqx

    from ..simulate import run_monte_carlo

    chk = settings.solver_check
    lines = ["## Solver cross-check", ""]
    facts = {}
    base = [
        *settings.overrides,
        *settings.user_overrides,
        f"solver.seeds={int(chk.get('seeds', 1))}",
        f"solver.duration_s={float(chk.get('duration_s', 2.0))!r}",
        f"solver.transient_s={float(chk.get('transient_s', 0.5))!r}",
    ]
    from ..config import load_config

    p = load_config(settings.config, base)
    ref_method = chk.get("reference_method", "kvaerno5")
    rows = [
        "| model | report solver | reference solver | rel. diff. RMS body acc. "
        "| rel. diff. RMS tyre load "
        "| steps (report / reference) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for model in chk.get("models", ["sf", "pf"]):
        a = run_monte_carlo(model, p)
        p_ref = eqx.tree_at(lambda q: q.solver, p, _replace_solver(p.solver, ref_method))
        b = run_monte_carlo(model, p_ref)
        db = float(np.max(np.abs(a.metrics["rms_body_acc_m_s2"] / b.metrics["rms_body_acc_m_s2"] - 1)))
        dt = float(np.max(np.abs(a.metrics["rms_tire_load_N"] / b.metrics["rms_tire_load_N"] - 1)))
        sa, sb = float(np.median(a.run.num_steps)), float(np.median(b.run.num_steps))
        facts[model] = {"body": db, "tyre": dt, "steps": [sa, sb], "run_s": [a.run_s, b.run_s]}
        rows.append(
            f"| {model} | {p.solver.method} | {ref_method} | {db:.1e} | {dt:.1e} | {sa:.0f} / {sb:.0f} |"
        )
    lines += [
        f"Short runs ({p.solver.seeds} seed x {p.solver.duration_s:g} s, transient "
        f"{p.solver.transient_s:g} s, rtol {p.solver.rtol:g}, atol {p.solver.atol:g}) of the report's "
        f"solver against {ref_method}:",
        "",
        *rows,
        "",
    ]
    return lines, facts


def _replace_solver(s, method: str):

    return dataclasses.replace(s, method=method)


# --------------------------------------------------------------------------- main
def run(args: argparse.Namespace) -> int:
    from .. import plots
    from ..chunks import clear_chunks
    from ..provenance import provenance
    from ..studies import STUDIES, compare_models, run_study, sweep
    from .sweep import sweep_csv

    t_start = time.perf_counter()
    cpu_start = os.times()
    settings = Settings(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    fig_dir = out / "figures"
    p = settings.params()
    # --set may have changed the run length: the sizes reported are those of the runs
    settings.duration_s, settings.transient_s = p.solver.duration_s, p.solver.transient_s
    settings.segment_s = min(settings.segment_cfg_s, p.solver.duration_s - p.solver.transient_s)
    kw = dict(
        chunk=settings.chunk,
        workers=settings.workers,
        progress=settings.progress,
        raise_on_failure=False,
        segment_s=settings.segment_s,
        # every finished chunk is kept until REPORT.md is written: a rerun after an interruption
        # resumes (atid_jax.chunks), with bitwise-identical numbers
        checkpoint=out / "checkpoint",
    )
    body: list[str] = []
    results_json: dict = {
        "settings": {
            "seeds": settings.seeds,
            "duration_s": settings.duration_s,
            "transient_s": settings.transient_s,
            "segment_s": settings.segment_s,
            "overrides": settings.overrides + settings.user_overrides,
            "config": settings.config,
            "report_config": str(settings.path),
            "scale": settings.scale,
        }
    }
    timings: dict[str, float] = {}
    study_facts: dict = {}
    comp_facts: dict | None = None
    asm_facts: dict | None = None
    failures: list[str] = []
    seeds = np.arange(p.solver.first_seed, p.solver.first_seed + settings.seeds)

    if "comparison" in settings.studies:
        t0 = time.perf_counter()
        comp = compare_models(p, seeds, **{k: v for k, v in kw.items()})
        figs = {
            "characteristics": "figures/study1_characteristics.png",
            "bars": "figures/study1_measures.png",
        }
        plots.save_figure(plots.comparison_characteristics_figure(comp), out / figs["characteristics"])
        plots.save_figure(plots.comparison_bars_figure(comp), out / figs["bars"])
        lines, facts = _comparison_section(comp, figs)
        comp_facts = facts
        body += lines
        results_json["comparison"] = {**comp.to_json(include_frf=False), "facts": facts}
        failures += comp.failures
        timings["comparison"] = time.perf_counter() - t0

    study_sections = []
    for key in settings.studies:
        if key == "comparison":
            continue
        st = STUDIES[key]
        t0 = time.perf_counter()
        res = run_study(st, p, seeds, **kw)
        figs = {
            "ratio": f"figures/study{st.number}_{key}_ratio.png",
            "characteristics": f"figures/study{st.number}_{key}_characteristics.png",
        }
        plots.save_figure(plots.ratio_figure(res, st), out / figs["ratio"])
        plots.save_figure(plots.characteristics_figure(res, None, st), out / figs["characteristics"])
        write_text_atomic(out / "figures" / f"study{st.number}_{key}.csv", sweep_csv(res))
        lines, facts = _study_section(st, res, figs, p)
        study_sections += lines
        study_facts[key] = facts
        results_json[key] = {**res.to_json(include_frf=False), "facts": facts}
        failures += res.failures
        timings[key] = time.perf_counter() - t0

    body += _dominance(study_facts, STUDIES)
    body += study_sections

    if settings.conditions and settings.conditions["studies"]:
        from . import _operating as op

        t0 = time.perf_counter()
        cs = settings.conditions
        base = op.Condition(p.road.iso_class, float(p.road.speed_kmh))
        c_seeds = seeds[: cs["seeds"]]
        cond_results = {}
        for c in op.conditions(cs["classes"], cs["speeds_kmh"], base):
            cond_results[c] = op.headline(op.at_condition(p, c), c_seeds, cs["studies"], kw)
            failures += cond_results[c]["failures"]
        body += op.render_conditions(cond_results, base, len(c_seeds), settings.duration_s, settings.transient_s)
        results_json["operating_conditions"] = [
            {"iso_class": c.iso_class, "speed_kmh": c.speed_kmh, **r} for c, r in cond_results.items()]
        timings["operating_conditions"] = time.perf_counter() - t0

    if settings.routing:
        from . import _operating as op

        t0 = time.perf_counter()
        rs = settings.routing
        routing = op.routing_comparison(p, seeds[: rs["seeds"]], kw, rs["r_values"], rs["models"],
                                        rs["clearance_values"])
        failures += routing["failures"]
        body += op.render_routing(routing)
        results_json["routing"] = routing
        timings["routing"] = time.perf_counter() - t0

    if settings.assumptions:
        t0 = time.perf_counter()
        asm_results = []
        a_seeds = seeds[: settings.assumption_seeds]
        for model, param, vals in settings.assumptions:
            asm_results.append(sweep(model, p, param, vals, a_seeds, **kw))
        figs = {"assumptions": "figures/assumptions_ratio.png"}
        plots.save_figure(_assumptions_figure(asm_results), out / figs["assumptions"])
        lines, asm_facts = _assumption_section(asm_results, figs)
        body += lines
        results_json["assumptions"] = {
            "sweeps": [r.to_json(include_frf=False) for r in asm_results],
            "facts": asm_facts,
        }
        for r in asm_results:
            failures += r.failures
        timings["assumptions"] = time.perf_counter() - t0

    if settings.solver_check:
        t0 = time.perf_counter()
        lines, facts = _solver_check(settings)
        body += lines
        results_json["solver_check"] = facts
        timings["solver_check"] = time.perf_counter() - t0

    total = time.perf_counter() - t_start
    cpu = os.times()
    cpu_s = (cpu.user - cpu_start.user) + (cpu.system - cpu_start.system)
    timings["total_wall_s"] = total
    timings["total_cpu_s"] = cpu_s
    results_json["timing"] = timings
    results_json["failures"] = failures
    results_json["provenance"] = provenance(p)
    write_json_atomic(fig_dir / "report_results.json", results_json)
    summary = _summary(comp_facts, study_facts, asm_facts, STUDIES)
    text = _header(settings, p, timings, failures, _command(args)) + summary + body + _footer(settings)
    write_text_atomic(out / "REPORT.md", "\n".join(text) + "\n")
    clear_chunks(kw["checkpoint"])
    print(f"wrote {out / 'REPORT.md'} ({total:.0f} s wall, {cpu_s:.0f} s CPU)")
    return 0


def _loadavg() -> str:
    try:
        return f"{os.getloadavg()[1]:.1f}"
    except OSError:
        return "n/a"


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this report."""
    parts = ["python -m atid_jax report", f"--out {args.out}"]
    parts += [f"--config {c}" for c in args.config or ()]
    for flag, value in (
        ("--report-config", args.report_config),
        ("--seeds", args.seeds),
        ("--duration", args.duration),
        ("--studies", args.studies),
        ("--workers", args.workers),
    ):
        if value is not None:
            parts.append(f"{flag} {value}")
    if args.scale != 1.0:
        parts.append(f"--scale {args.scale:g}")
    parts += [f"--set {o}" for o in args.overrides]
    parts += [
        f
        for f, on in (("--no-assumptions", args.no_assumptions), ("--no-solver-check", args.no_solver_check))
        if on
    ]
    return " ".join(parts)


def _header(settings: Settings, p, timings, failures, cmd: str) -> list[str]:
    configs = " + ".join(f"`{c}`" for c in settings.config)
    lines = [
        "# Studies of the ATID suspension with a ball-screw inerter actuator — results",
        "",
        f"Generated by `{cmd}` from {configs} and `{settings.path}`; every number below "
        "is formatted from the results of that run (also in `figures/report_results.json` and one CSV "
        "per study). Do not edit by hand: rerun the command.",
        "",
        f"- Runs: {settings.seeds} road seeds per value (the same seeds for every model and value), "
        f"{p.solver.duration_s:g} s simulated per seed of which the first {p.solver.transient_s:g} s are "
        f"discarded; ISO 8608 class {p.road.iso_class}, {p.road.speed_kmh:g} km/h; r = "
        f"{p.control.r_kg:g} kg unless stated.",
        f"- Solver: {p.solver.method}, rtol {p.solver.rtol:g}, atol {p.solver.atol:g}; outputs at "
        f"{p.solver.save_rate_hz:g} Hz.",
        "- Ratios (MODEL.md §5): screw parameters divide the SF measure by the linear (ideal-inerter) "
        "time-domain measure, gear parameters the PF measure by the SF measure, on the same road; "
        "the ratio is formed per seed, and its mean and Student-t 95 % interval over seeds are given.",
        f"- Characteristics: H1 = S_qy / S_qq (Welch, Hann, {settings.segment_s:g} s segments, 50 % "
        "overlap), spectra pooled over seeds; the band is the 95 % interval of the per-seed gains. "
        "The Hann window smooths the gain over ~1.5 / segment, which biases the estimate by a few "
        "per cent at the body-mode peak (see tests/test_frf.py for the linear-limit check).",
        f"- Each study runs as one compiled program of its model (vmap over values x seeds; one program "
        f"per model serves every study), called in chunks of {settings.chunk} values on "
        f"{settings.workers} thread(s). Time of this run: "
        f"{timings['total_wall_s'] / 60:.1f} min wall, {timings['total_cpu_s'] / 60:.1f} min CPU on "
        f"{os.cpu_count()} cores ({platform.machine()}, load average {_loadavg()} at the end, other "
        "processes included: wall time above CPU time means the cores were shared); per study: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items() if not k.startswith("total"))
        + ".",
    ]
    if failures:
        lines.append(f"- **{len(failures)} solver failure(s)** — reported in the studies below.")
    else:
        lines.append("- No solve failed, including the extremes of every range (zero values included).")
    lines.append("")
    return lines


def _footer(settings: Settings) -> list[str]:
    return [
        "## Caveats",
        "",
        f"- Monte-Carlo size: {settings.seeds} seeds of {settings.duration_s - settings.transient_s:g} s. "
        "Differences smaller than the confidence intervals are not resolved; the paired ratios cancel "
        "most of the road-to-road variation, the absolute RMS values do not.",
        "- The parameters marked [assumed] in MODEL.md §3 (contact and mesh stiffness and damping, node "
        "mass) are not given by the source; their section above shows how much the ratios move with them.",
        "- Friction and dead-zones are smoothed with the widths of the [smoothing] config section; "
        "very small friction or clearance values are resolved only down to those widths.",
        "",
    ]
