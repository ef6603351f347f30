"""The repository stands alone: it cites no document it does not contain, and every cited doc exists."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tracked_text_files() -> list[Path]:
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / n for n in names.splitlines() if n.endswith((".py", ".md", ".c", ".h", ".toml", ".sh", ".txt"))]


def test_no_file_cites_a_document_outside_the_repository():
    outside = re.compile(r"DESIGN\.md|\.\./shared")
    me = Path(__file__).resolve()
    found = [f"{p.relative_to(ROOT)}:{i}" for p in _tracked_text_files() if p.resolve() != me
             for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1) if outside.search(line)]
    assert found == []


def test_every_cited_docs_file_exists():
    cited = re.compile(r"docs/([\w.-]+\.md)")
    missing = {f"docs/{name}" for p in _tracked_text_files()
               for name in cited.findall(p.read_text(errors="replace")) if not (ROOT / "docs" / name).is_file()}
    assert missing == set()
