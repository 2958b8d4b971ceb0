"""The documentation runs and matches the code: generated pages equal their
generators, every Python and shell code block in docs/ runs, and no
relative link is dead."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tsph_core.docs import case_markdown, models_markdown

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def test_case_file_docs_match_the_schema():
    doc = (ROOT / "docs" / "case-file.md").read_text()
    assert doc.strip() == case_markdown().strip(), \
        "regenerate: tsph schema --markdown > docs/case-file.md"


def test_models_doc_is_generated_from_the_declarations():
    doc = (ROOT / "docs" / "models.md").read_text()
    assert doc.strip() == models_markdown().strip(), \
        "regenerate: tsph models --markdown > docs/models.md"
    for name in ("gamma", "pc0", "lambda", "kappa", "sigma_y0", "sigma_y_min"):
        assert f"| `{name}` |" in doc


def blocks(page):
    """``(language, code)`` of the page's fenced blocks, in order."""
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(page.read_text())]


@pytest.mark.parametrize("page", [p for p in DOCS if any(lang in ("python", "bash")
                                                         for lang, _ in blocks(p))],
                         ids=lambda p: p.name)
def test_code_blocks_run(page, tmp_path, monkeypatch):
    """Each page's Python blocks run in one namespace and its shell blocks
    with ``bash -e``, in order, in an empty folder."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MPLBACKEND": "Agg"}
    namespace = {"__name__": f"docs_{page.stem}"}
    ran = 0
    for k, (lang, code) in enumerate(blocks(page)):
        if lang == "python":
            exec(compile(code, f"{page.name}, block {k + 1}", "exec"), namespace)
        elif lang == "bash":
            done = subprocess.run(["bash", "-e", "-c", code], cwd=tmp_path, env=env,
                                  capture_output=True, text=True)
            assert done.returncode == 0, f"{page.name}, block {k + 1}:\n{code}\n{done.stderr}"
        else:
            continue
        ran += 1
    assert ran > 0


def test_no_dead_relative_links():
    dead = []
    for page in DOCS + [ROOT / "README.md", ROOT / "plugins_example" / "README.md"]:
        for target in LINK.findall(page.read_text()):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            if not path.exists():
                dead.append(f"{page.relative_to(ROOT)}: {target}")
    assert not dead, dead


def test_index_links_every_page():
    index = (ROOT / "docs" / "index.md").read_text()
    linked = {Path(t.split("#")[0]).name for t in LINK.findall(index)}
    missing = [p.name for p in DOCS if p.name != "index.md" and p.name not in linked]
    assert not missing, missing


def test_sweep_file_docs_match_the_declaration():
    from tsph_core.docs import sweep_markdown

    doc = (ROOT / "docs" / "sweeps.md").read_text()
    start = doc.index("<!-- generated from tsph_core.sweeps.Sweep")
    end = doc.index("<!-- end of the generated part -->")
    generated = doc[start:end].split("\n", 1)[1]
    assert generated.strip() == sweep_markdown().strip(), \
        "regenerate the sweep-file tables of docs/sweeps.md from tsph_core.docs.sweep_markdown()"
