"""Which stiff mode sets the explicit step? Steps of tsit5 against the node mass and the friction width.

sf, the default config (tsit5, rtol 1e-6), 2 seeds x 5 s: the steps per seed and the RMS body
acceleration for the paper's node mass (0.5 kg: node / screw-nut contact mode near -3.4e4 1/s),
a 10x heavier node (a probe only: it changes the physics), and the paper node with a 100x wider
screw-friction smoothing. If the node mode limits the step, the heavier node cuts the steps;
if the friction band did, the wider width would. Writes benchmarks/results_stiff_mode_steps.json.

    python benchmarks/stiff_mode_steps.py     # ~2 min on 2 cores
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _util import HERE, fmt_table, write_json  # noqa: E402

from atid_jax.config import load_config  # noqa: E402
from atid_jax.simulate import run_monte_carlo  # noqa: E402

CASES = {
    "paper (node 0.5 kg, screw width 0.005 rad/s)": [],
    "node 5 kg": ["screw.node_mass_kg=5.0"],
    "screw width 0.5 rad/s": ["smoothing.screw_speed_width_rad_s=0.5"],
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--out", default=str(HERE / "results_stiff_mode_steps.json"))
    args = ap.parse_args(argv)
    base = [f"solver.duration_s={args.duration}", "solver.transient_s=1.0", f"solver.seeds={args.seeds}",
            'solver.method="tsit5"']
    rows = []
    for name, extra in CASES.items():
        r = run_monte_carlo("sf", load_config(overrides=base + extra))
        rows.append({"case": name, "steps_per_seed": float(np.mean(np.asarray(r.run.num_steps))),
                     "rms_body_acc_m_s2": float(np.mean(r.metrics["rms_body_acc_m_s2"]))})
    ref = rows[0]
    for row in rows:
        row["steps_vs_paper"] = row["steps_per_seed"] / ref["steps_per_seed"]
        row["body_acc_vs_paper"] = row["rms_body_acc_m_s2"] / ref["rms_body_acc_m_s2"] - 1.0
    print(fmt_table(rows, [("case", "case", ""), ("steps_per_seed", "steps / seed", ".0f"),
                           ("steps_vs_paper", "x paper", ".2f"), ("rms_body_acc_m_s2", "RMS body acc", ".4f"),
                           ("body_acc_vs_paper", "change", "+.2%")]))
    write_json(args.out, {"settings": vars(args), "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
