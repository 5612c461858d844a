"""The README is executable: every `asvctl` command in its code blocks runs as written in a fresh folder.

The README says which budgets the suite shortens (``--episodes 600`` -> 2, ``--duration 600`` -> 60,
``--seeds 0-4`` -> 0, ``--trials 40`` -> 1 trial of one 5 s repeat, ``--repeats 10`` -> 2 of 5 s);
nothing else is changed. ``make demo`` and ``make test`` are what CI and the fresh-clone check run.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORTER = {"--episodes 600": "--episodes 2", "--duration 600": "--duration 60", "--seeds 0-4": "--seeds 0",
           "--trials 40": "--trials 1 --repeats 1 --duration 5", "--repeats 10": "--repeats 2 --duration 5"}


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


def test_every_readme_command_runs_as_written(tmp_path, monkeypatch):
    """Every command, in order, in one fresh folder. ``asvctl ...`` lines run in this process through the
    console script's own entry point (``asvctl.cli.run``: the same program without a new interpreter per
    line, the suite's longest test otherwise); the shell expands globs as it would; ``python -c`` lines
    run as a subprocess. Long: it is the README end to end, a sweep on Ray included."""
    import glob
    import os
    import shlex

    from asvctl.cli import run

    exe = Path(sys.executable).parent / "asvctl"
    assert exe.is_file(), "the console script is installed with the package"
    (tmp_path / "examples").symlink_to(ROOT / "examples")  # a fresh clone's examples/, beside the outputs
    env = {**os.environ, "PATH": f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}"}  # the venv's asvctl/python
    cmds = readme_commands(with_env=True)
    assert any(c.startswith("PYTHONPATH=examples asvctl compare") for c in cmds)
    monkeypatch.chdir(tmp_path)
    for cmd in cmds:
        for long, short in SHORTER.items():
            cmd = cmd.replace(long, short)
        if cmd.startswith("python -c"):
            proc = subprocess.run(cmd, shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=600,
                                  env=env)
            assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
            continue
        words = shlex.split(cmd)
        with monkeypatch.context() as m:
            while "=" in words[0]:  # VAR=value before the command: PYTHONPATH extends the import path
                key, _, value = words.pop(0).partition("=")
                m.setenv(key, value)
                if key == "PYTHONPATH":
                    m.syspath_prepend(str(tmp_path / value))
            assert words[0] == "asvctl"
            argv = [x for w in words[1:] for x in (sorted(glob.glob(w)) if any(c in w for c in "*?[") and
                                                   glob.glob(w) else [w])]
            code = run(argv)
        assert code == 0, cmd
    assert (tmp_path / "out" / "cmp" / "report.html").is_file()
    assert (tmp_path / "out" / "compare" / "report.html").is_file()
