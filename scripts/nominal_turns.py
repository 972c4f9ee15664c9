"""The plan skid-steers its own model: planned and achieved yaw rate in a nominal loop.

    python scripts/nominal_turns.py [--mu 0.5] [--seconds 3]

The MPC (saturating tire, 100 Hz) against its own model as the plant
(:class:`mpc_expert.nominal.NominalPlant`), from standstill, for 0.3, 1.0 and 2.5 rad/s in place
and at 0.5 m/s; means over the last second. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from legowheel_gym.tire import TireParams  # noqa: E402
from mpc_expert.nominal import turn_in_loop  # noqa: E402
from mpc_expert.problem import LegoWheelOCP  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mu", type=float, default=0.5)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    ocp = LegoWheelOCP(tire=TireParams(mu=args.mu))
    print("| command | in place: achieved / planned (rad/s) | at 0.5 m/s: achieved / planned |\n|---|---|---|")
    for wz in (0.3, 1.0, 2.5):
        cells = [turn_in_loop(ocp, vx, wz, args.seconds) for vx in (0.0, 0.5)]
        print(f"| {wz} rad/s | " + " | ".join(f"{c['achieved_rad_s']:.3f} / {c['planned_rad_s']:.3f}" for c in cells) + " |")


if __name__ == "__main__":
    main()
