"""scripts/bench_env.py end to end on a tiny budget: the JSON it writes (not the speed)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from legowheel_gym import ENV_IDS

ROOT = Path(__file__).resolve().parent.parent


def test_bench_env_writes_ratios_beside_the_raw_baseline(tmp_path):
    out = tmp_path / "bench" / "env.json"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_env.py"), "--seconds", "0.05", "--json", str(out)],
                   check=True, capture_output=True, timeout=300)
    result = json.loads(out.read_text())
    assert set(result["envs"]) == set(ENV_IDS)
    for env_id, r in result["envs"].items():
        assert all(math.isfinite(v) and v > 0 for v in r.values()), env_id
        # ten 500 Hz substeps per 50 Hz step, and the ratio is against the raw stepping beside it
        assert r["substeps_per_s"] == pytest.approx(10 * r["env_steps_per_s"])
        assert r["ratio"] == pytest.approx(r["substeps_per_s"] / r["raw_steps_per_s"])
    assert result["ant_v5_steps_per_s"] > 0
