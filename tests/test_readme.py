"""The README runs as written, stays a short manual, and its and docs/'s references resolve."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"
PYTHON_BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)


def _section(title: str) -> str:
    return README.split(f"\n## {title}", 1)[1].split("\n## ", 1)[0]


def test_the_quick_start_has_an_environment_the_expert_and_a_policy():
    blocks = re.findall(r"```python\n(.*?)```", _section("Quick start"), re.S)
    assert len(blocks) >= 3, "the quick start shows an environment, the expert and a policy"
    assert any("from mpc_expert import MPCExpert, ExpertConfig" in b for b in blocks)
    assert any("load_policy(" in b for b in blocks)


@pytest.mark.parametrize("index", range(len(PYTHON_BLOCKS)))
def test_every_python_block_runs(index):
    code = PYTHON_BLOCKS[index]
    exec(compile(code, f"README.md (python block {index + 1})", "exec"), {"__name__": "readme"})


def test_the_readme_is_at_most_300_lines():
    assert len(README.splitlines()) <= 300


def _markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def test_links_and_docs_paths_resolve():
    missing = []
    for md in _markdown_files():
        text = md.read_text()
        for target in re.findall(r"\]\(([^)\s]+)\)", text):  # markdown links and images
            if re.match(r"[a-z]+://", target) or target.startswith("#"):
                continue
            if not (md.parent / target.split("#", 1)[0]).exists():
                missing.append(f"{md.relative_to(ROOT)}: ({target})")
        for target in re.findall(r"`(docs/[^`\s]+)`", text):  # docs/ paths named in code spans
            if not (ROOT / target.split("#", 1)[0]).exists():
                missing.append(f"{md.relative_to(ROOT)}: `{target}`")
    assert not missing, "references to files that do not exist:\n" + "\n".join(missing)


def test_docs_holds_only_what_the_readme_or_the_index_cites():
    cited = README + (DOCS / "index.md").read_text()
    uncited = [p.name for p in sorted(DOCS.iterdir())
               if p.name != "index.md" and p.name not in cited]
    assert not uncited, f"docs/ entries that neither README.md nor docs/index.md cites: {uncited}"
