"""Write ``assets/legowheel_haa.xml``, the HAA variant, derived from ``assets/legowheel.xml``.

    python scripts/make_haa_asset.py [--check]

``--check`` exits non-zero when the committed file differs from a fresh derivation.
"""

from __future__ import annotations

import argparse
import sys

from legowheel_gym import robot


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    text = robot.haa_variant_xml(robot.ASSET_PATH.read_text())
    if args.check:
        current = robot.HAA_ASSET_PATH.read_text() if robot.HAA_ASSET_PATH.exists() else ""
        if current != text:
            print(f"{robot.HAA_ASSET_PATH} is out of date: run scripts/make_haa_asset.py", file=sys.stderr)
            return 1
        return 0
    robot.HAA_ASSET_PATH.write_text(text)
    print(f"wrote {robot.HAA_ASSET_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
