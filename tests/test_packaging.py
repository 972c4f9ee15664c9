"""Package boundaries: the expert and the environments never load the learning stack, and every
package of the tree is installed."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEARNING = ("torch", "stable_baselines3", "legowheel_learn")

# imports the package, then each of its modules, and names the first import that loaded the learning stack
_PROBE = """
import importlib, pkgutil, sys
learning = {learning!r}
def loaded():
    return [m for m in learning if m in sys.modules]
pkg = importlib.import_module({package!r})
assert not loaded(), f"import {package} loaded {{loaded()}}"
for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
    importlib.import_module(info.name)
    assert not loaded(), f"import {{info.name}} loaded {{loaded()}}"
"""


@pytest.mark.parametrize("package", ["mpc_expert", "legowheel_gym"])
def test_the_expert_and_the_environments_do_not_import_torch_or_sb3(package):
    # a fresh interpreter: this test process has torch loaded by other tests
    run = subprocess.run([sys.executable, "-c", _PROBE.format(learning=LEARNING, package=package)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]


def test_every_package_of_the_tree_is_listed_for_installation():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tops = [d for d in ROOT.iterdir() if (d / "__init__.py").exists() and not d.name.startswith(".")]
    found = {".".join(init.parent.relative_to(ROOT).parts) for top in tops for init in top.rglob("__init__.py")}
    assert listed == found
