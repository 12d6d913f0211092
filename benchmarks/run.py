"""All performance benchmarks, and the performance targets checked against their results.

Runs the component benchmarks, each in its own process (so that one's compile caches and
threads do not disturb another's timings), then reads their JSON files and prints one table:
each target, the measured value, and whether it is met.

    component        script              what it measures
    solver accuracy  solvers.py          RMS metric error of the config's solver vs dopri8 at rtol 1e-10
    throughput       montecarlo.py       64 seeds x 20 s, JAX vs NumPy + solve_ivp (RK45, LSODA); floor
    gradients        gradients.py        value-and-gradient vs forward cost; SciPy central FD; memory
    gradient check   gradient_check.py   reverse / forward-mode gradients vs central FD, tsit5 and kvaerno5
    scaling          scaling.py          time vs seeds and vs duration (table, fits, plot)

    python benchmarks/run.py                  # everything (hours of CPU on 2 cores) -> results.json
    python benchmarks/run.py --quick          # every component small (~4 min on 2 cores) -> quick/
    python benchmarks/run.py --summary-only   # re-read the component JSONs, rebuild results.json
    python benchmarks/run.py --only montecarlo,scaling

The full run writes the component JSONs next to this file (results_*.json, solvers.json) and
the summary to benchmarks/results.json; --quick writes everything under benchmarks/quick/, so
a smoke run never overwrites the full results. Every number in the summary is copied from a
component JSON, which records its settings, machine, load and package versions.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _util import HERE, fmt_table, write_json  # noqa: E402

from atid_jax.config import load_config  # noqa: E402

# name -> (script, arguments of the full run, of the quick run, output file name)
COMPONENTS: dict[str, tuple[str, list[str], list[str], str]] = {
    # quick: only the config's solver (the accuracy target), not the whole solver comparison
    "solvers": ("solvers.py", ["--duration", "5"], ["--quick", "--methods", "tsit5", "--no-variants"],
                "solvers.json"),
    "montecarlo": ("montecarlo.py", ["--method", "tsit5", "--scipy-duration-sf", "1.0",
                                     "--scipy-duration-pf", "0.5"], ["--quick"], "results_montecarlo.json"),
    "gradients": ("gradients.py", [], ["--quick"], "results_gradients.json"),
    "gradient_check": ("gradient_check.py", [], ["--quick"], "results_gradient_check.json"),
    "scaling": ("scaling.py", [], ["--quick"], "results_scaling.json"),
}

# the targets of the performance issue
THROUGHPUT_TARGET = 300.0  # JAX / SciPy seed-seconds per second
COMPILE_TARGET_S = 60.0
ACCURACY_TARGET = 5e-3  # relative error of every RMS metric vs the tight reference
GRADIENT_COST_TARGET = 4.0  # value-and-gradient / forward
FD_SPEEDUP_TARGET = 500.0  # SciPy central-FD gradient / JAX gradient
GRADIENT_FD_TOLERANCE = 0.02  # |g_AD - g_FD| / max |g_FD|: a right gradient, not an exact one


def run_component(name: str, quick: bool, folder: Path) -> dict[str, Any]:
    script, full_args, quick_args, out_name = COMPONENTS[name]
    out = folder / out_name
    cmd = [sys.executable, str(HERE / script), *(quick_args if quick else full_args), "--out", str(out)]
    if name == "scaling":
        cmd += ["--plot", str(folder / "scaling.png")]
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, cwd=HERE.parent).returncode
    return {"component": name, "command": " ".join(cmd[1:]), "returncode": rc,
            "wall_s": time.perf_counter() - t0}


def _load(folder: Path, name: str) -> dict | None:
    path = folder / COMPONENTS[name][3]
    if not path.exists():
        return None
    return json.loads(path.read_text())["results"]


def _row(target: str, measured: str, met: bool | None, source: str) -> dict[str, Any]:
    return {"target": target, "measured": measured,
            "met": {True: "yes", False: "NO", None: "-"}[met], "source": source}


def summarise(folder: Path) -> list[dict[str, Any]]:
    """The target table from the component JSONs found in `folder` (missing ones are skipped)."""
    rows: list[dict[str, Any]] = []
    sv = _load(folder, "solvers")
    if sv is not None:
        s = load_config().solver  # the accuracy target is for the default config's solver
        for model in ("sf", "pf"):
            cand = [r for r in sv["rows"] if r.get("model") == model and r.get("method") == s.method
                    and r.get("variant") == "default"
                    and (r.get("rtol"), r.get("atol")) == (s.rtol, s.atol) and "err_rms_max" in r]
            for r in cand:
                e = r["err_rms_max"]
                rows.append(_row(f"{model}: every RMS metric within {ACCURACY_TARGET:.1%} of the reference",
                                 f"max rel. error {e:.1e} ({s.method} rtol {r['rtol']:g})",
                                 e <= ACCURACY_TARGET, "solvers.json"))
    mc = _load(folder, "montecarlo")
    if mc is not None:
        for r in mc["ratios"]:
            cpu, wall = r["cpu_throughput_ratio"], r["throughput_ratio"]
            rows.append(_row(f"{r['model']}: throughput >= {THROUGHPUT_TARGET:g}x SciPy {r['scipy_method']}",
                             f"{cpu:.0f}x CPU time, {wall:.0f}x wall", cpu >= THROUGHPUT_TARGET,
                             "results_montecarlo.json"))
        for r in mc["rows"]:
            if r.get("engine") == "jax":
                rows.append(_row(f"{r['model']}: compile < {COMPILE_TARGET_S:g} s",
                                 f"{r['compile_s']:.0f} s ({r['seeds']} seeds x {r['duration_s']:g} s)",
                                 r["compile_s"] < COMPILE_TARGET_S, "results_montecarlo.json"))
        for r in mc.get("rhs_cost", []):
            rows.append(_row(f"{r['model']}: distance from the arithmetic floor",
                             f"{r['jax_cpu_median_s'] / r['floor_flops_s']:.0f}x the matmul-rate floor, "
                             f"{r['jax_cpu_median_s'] / r['floor_batched_rhs_s']:.1f}x the batched-RHS floor",
                             None, "results_montecarlo.json"))
    gr = _load(folder, "gradients")
    if gr is not None:
        ch = gr.get("chosen", {})
        if ch:
            rows.append(_row(f"gradient <= {GRADIENT_COST_TARGET:g}x forward ({len(gr['variables'])} variables)",
                             f"{ch['cpu_ratio_vs_forward']:.2f}x CPU, {ch['wall_ratio_vs_forward']:.2f}x wall "
                             f"({ch['case']})", ch["cpu_ratio_vs_forward"] <= GRADIENT_COST_TARGET,
                             "results_gradients.json"))
        best = min((r for r in gr["rows"] if r.get("kind") == "grad" and r.get("ok")),
                   key=lambda r: r["cpu_median_s"], default=None)
        for f in gr.get("fd", []):
            if "ratio_vs_best_jax_gradient" in f and best is not None:
                wall = f["ratio_vs_best_jax_gradient"]
                cpu = f["fd_gradient_est_cpu_s"] / best["cpu_median_s"]
                rows.append(_row(f"gradient >= {FD_SPEEDUP_TARGET:g}x SciPy central FD ({f['engine']})",
                                 f"{cpu:.0f}x CPU time, {wall:.0f}x wall", cpu >= FD_SPEEDUP_TARGET,
                                 "results_gradients.json"))
        mem = gr.get("memory", [])
        if mem:
            extra = [m["grad_total_MB"] - m["forward_temp_MB"] for m in mem]
            text = ", ".join(f"{m['duration_s']:g} s: {m['grad_total_MB']:.2f} MB (gradient adds {e:.2f})"
                             for m, e in zip(mem, extra, strict=True))
            flat = max(extra) - min(extra) <= 0.05 * max(extra)
            rows.append(_row("gradient memory independent of duration", text, flat, "results_gradients.json"))
    gc = _load(folder, "gradient_check")
    if gc is not None:
        for r in gc["rows"]:
            worst = max(r["reverse_error"], r["forward_error"])
            ref = gc["reference"]
            rows.append(_row(f"gradient = central FD ({r['method']})",
                             f"reverse {r['reverse_error']:.1e}, forward {r['forward_error']:.1e} of the largest "
                             f"component (FD of {ref['method']}, spread {ref['fd_spread']:.1e})",
                             worst <= GRADIENT_FD_TOLERANCE, "results_gradient_check.json"))
    sc = _load(folder, "scaling")
    if sc is not None:
        for series in ("seeds", "duration"):
            f = sc["fits"].get(f"{series}_cpu") or sc["fits"][series]
            rows.append(_row(f"time linear in {series}",
                             f"CPU = {f['intercept_s']:.3g} s + {f['slope_s_per_unit']:.3g} s x n, "
                             f"R^2 {f['r2']:.3f}, log-log slope {f['loglog_slope']:.2f}",
                             None, "results_scaling.json"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="every component at its --quick size, under quick/")
    ap.add_argument("--summary-only", action="store_true", help="do not run; summarise the existing JSONs")
    ap.add_argument("--only", default=",".join(COMPONENTS), help="comma-separated components to run")
    ap.add_argument("--out", default=None, help="summary JSON (default results.json, or quick/results.json)")
    args = ap.parse_args(argv)
    folder = HERE / "quick" if args.quick else HERE
    folder.mkdir(exist_ok=True)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in COMPONENTS]
    if unknown:
        ap.error(f"--only: unknown component(s) {', '.join(unknown)}; expected {', '.join(COMPONENTS)}")
    runs = [] if args.summary_only else [run_component(n, args.quick, folder) for n in names]
    failed = [r["component"] for r in runs if r["returncode"] != 0]
    rows = summarise(folder)
    print(fmt_table(rows, [(k, k, "") for k in ("target", "measured", "met", "source")]))
    out = Path(args.out) if args.out else folder / "results.json"
    write_json(out, {"quick": args.quick, "runs": runs, "targets": rows})
    print(f"wrote {out}")
    if failed:
        print(f"failed component(s): {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
