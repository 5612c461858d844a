"""The repository stands alone: every repository path that README.md and docs/ name is in git.

Paths are the backticked words and Markdown link targets that start with one of the repository's own
folders (asvctl/, docs/, examples/, benchmarks/, tests/, .ci/) or name a file at its root. What a
command writes (out/, runs/, sweeps/, logs/) is not a repository path and is not checked.
"""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OWN = ("asvctl/", "docs/", "examples/", "benchmarks/", "tests/", ".ci/")
ROOT_FILES = ("README.md", "CHANGELOG.md", "Makefile", "pyproject.toml", "constraints.txt")


def tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return set(out.split())


def named_paths(text: str) -> set[str]:
    words = re.findall(r"`([^`\s]+)`", text) + re.findall(r"\]\(([^)\s#]+)", text)
    found = set()
    for w in words:
        w = w.rstrip(".,;:)").split("::")[0]
        if w.startswith("./"):
            w = w[2:]
        if any(ch in w for ch in "*<>{}$") or "://" in w or re.fullmatch(r"[\w.]+/\w+-v\d+", w):
            continue  # a pattern, an address, a gymnasium id (asvctl/Tracking-v0)
        if w.startswith(OWN) or w in ROOT_FILES:
            found.add(w)
    return found


def test_every_repository_path_the_docs_name_is_in_git():
    files = tracked()
    folders = {str(Path(f).parent) + "/" for f in files} | {"/".join(f.split("/")[:k]) + "/" for f in files
                                                            for k in range(1, f.count("/") + 1)}
    missing = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for path in sorted(named_paths(doc.read_text())):
            if path in files or path.rstrip("/") + "/" in folders:
                continue
            if doc.parent.name == "docs" and f"docs/{path}" in files:  # a link relative to docs/
                continue
            missing.append(f"{doc.relative_to(ROOT)}: {path}")
    assert missing == []


def test_the_checker_sees_paths_in_backticks_and_links():
    text = "see `benchmarks/x.py` and [it](docs/a.md), not `out/cmp` nor `asvctl/*.py`"
    assert named_paths(text) == {"benchmarks/x.py", "docs/a.md"}
