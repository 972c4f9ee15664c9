"""The README's quick start runs as written."""

import re
from pathlib import Path


def test_the_quick_start_code_runs():
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, "the quick start has no python block"
    for code in blocks:
        exec(compile(code, "README.md (quick start)", "exec"), {})
