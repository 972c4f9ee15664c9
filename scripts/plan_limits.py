"""Which terrains does the trajectory planner plan? A grid of stairs and trenches, with and without the body NLP.

    python scripts/plan_limits.py [--out docs/plan_limits.md]

For stairs of rise 0.04-0.12 m at runs 0.35-0.60 m and trenches of 0.10-0.19 m, the plan of the
default start (heading 0, the dynamics stage off: it certifies, it does not refuse) with the body
NLP (``PlanOptions(optimise_body=True)``, the default) and with the sequencer's rule-placed body.
A cell is the plan's least CoM support margin (cm), or the check that refused it. Plans only,
no closed loop.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from legowheel_gym.terrain import Stairs, Trench  # noqa: E402
from mpc_expert.planner import PlanInfeasible, PlanOptions, plan_crossing  # noqa: E402

RISES = (0.04, 0.06, 0.07, 0.08, 0.10, 0.12)
RUNS = (0.35, 0.40, 0.45, 0.50, 0.60)
TRENCHES = (0.10, 0.12, 0.15, 0.18, 0.185, 0.19)
REASONS = (("reach", "reach"), ("leaves its limits", "HFE/KFE limit"), ("support polygon", "support"),
           ("clearance", "clearance"), ("trunk", "trunk clearance"), ("no stop fits", "no stop fits"))


def cell(terrain, optimise_body: bool) -> str:
    """The least CoM margin (cm) of the plan, or why there is none."""
    try:
        plan = plan_crossing(terrain, options=PlanOptions.for_terrain(terrain, optimise=False, optimise_body=optimise_body))
    except PlanInfeasible as err:
        return next((short for key, short in REASONS if key in str(err)), str(err)[:40])
    return f"{100 * plan.checks['min_support_margin_m']:.1f}"


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/plan_limits.md"))
    args = ap.parse_args(argv)
    start = time.perf_counter()
    lines = ["# Terrains the trajectory planner plans", "", "Regenerate: `python scripts/plan_limits.py`", "",
             "Least CoM support margin of the plan (cm) with the body NLP; in brackets with the sequencer's "
             "rule-placed body; or the check that refused the plan. Plans at heading 0, no closed loop.", "",
             "| stairs rise \\ run (m) | " + " | ".join(f"{r:.2f}" for r in RUNS) + " |", "|---|" + "---|" * len(RUNS)]
    for rise in RISES:
        cells = [f"{cell(Stairs(rise_m=rise, run_m=run), True)} ({cell(Stairs(rise_m=rise, run_m=run), False)})"
                 for run in RUNS]
        lines.append(f"| {rise:.2f} | " + " | ".join(cells) + " |")
    lines += ["", "| trench length (m) | " + " | ".join(f"{t:g}" for t in TRENCHES) + " |", "|---|" + "---|" * len(TRENCHES),
              "| body NLP (sequencer) | " + " | ".join(f"{cell(Trench(length_m=t), True)} ({cell(Trench(length_m=t), False)})"
                                                    for t in TRENCHES) + " |", ""]
    text = "\n".join(lines)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return text


if __name__ == "__main__":
    main()
