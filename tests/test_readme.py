"""The README is executable: every `asvctl` command in its code blocks runs as written in a fresh folder.

The README says which budgets the suite shortens (``--episodes 600`` -> 2, ``--duration 600`` -> 60,
``--seeds 0-4`` -> 0);
nothing else is changed. ``make demo`` and ``make test`` are what CI and the fresh-clone check run.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORTER = {"--episodes 600": "--episodes 2", "--duration 600": "--duration 60", "--seeds 0-4": "--seeds 0"}


def readme_commands(with_env: bool = False) -> list[str]:
    """Lines of the README's indented code blocks that start with ``asvctl``, comments stripped.

    ``with_env``: also those that set environment variables first (``PYTHONPATH=examples asvctl ...``)
    and ``python -c`` lines.
    """
    text = (ROOT / "README.md").read_text()
    pattern = r"^    ((?:[A-Z_]+=\S+ )*asvctl .*|python -c .*)$" if with_env else r"^    (asvctl .*)$"
    cmds = []
    for line in text.splitlines():
        m = re.match(pattern, line)
        if m:
            cmds.append(m.group(1).split("  #")[0].strip())
    return cmds


def test_the_readme_names_the_five_stages_in_order():
    cmds = readme_commands()
    stages = [c.split()[1] for c in cmds]
    first = {s: stages.index(s) for s in ("track", "identify", "train", "compare", "report")}
    assert first["track"] < first["identify"] < first["train"] < first["compare"] < first["report"]


def test_every_readme_command_runs_as_written(tmp_path):
    import os

    exe = Path(sys.executable).parent / "asvctl"
    assert exe.is_file(), "the console script is installed with the package"
    (tmp_path / "examples").symlink_to(ROOT / "examples")  # a fresh clone's examples/, beside the outputs
    env = {**os.environ, "PATH": f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}"}  # the venv's asvctl/python
    cmds = readme_commands(with_env=True)
    assert any(c.startswith("PYTHONPATH=examples asvctl compare") for c in cmds)
    for cmd in cmds:
        for long, short in SHORTER.items():
            cmd = cmd.replace(long, short)
        proc = subprocess.run(cmd, shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
        assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    assert (tmp_path / "out" / "cmp" / "report.html").is_file()
    assert (tmp_path / "out" / "compare" / "report.html").is_file()
