"""The reference the bench scripts compare against: the source tree of a base commit, run in the
same bench run (fresh processes) back to back with the working tree.

``base_tree()`` extracts the commit's files (``git archive``, no worktree registered) into
bench/out/base-<commit>/ once and returns that directory: run ``python -m tapeplan`` with it as the
working directory and on PYTHONPATH (``env_with``) to run the
base commit's tapeplan.  numba's caches of its kernels are written there, so only the first run
after extracting compiles them (run a warm-up first).
"""

from __future__ import annotations

import io
import os
import subprocess
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The commit issue 22's targets are measured against.
BASE_COMMIT = "d15ff8f"


def base_tree(commit: str = BASE_COMMIT) -> Path:
    """The tree of ``commit`` under bench/out/base-<commit>/ (extracted once)."""
    where = ROOT / "bench" / "out" / f"base-{commit}"
    if not (where / "tapeplan" / "__init__.py").exists():
        data = subprocess.run(["git", "archive", "--format=tar", commit, "tapeplan", "tests/data"], cwd=ROOT,
                              check=True, capture_output=True).stdout
        where.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(data)) as tar:
            tar.extractall(where, filter="data")
    return where


def env_with(tree: Path, bytecode: bool | None = None) -> dict:
    """The environment that runs tapeplan from ``tree`` (PYTHONPATH first).

    ``bytecode`` True: Python writes and uses .pyc files (as an installed package has them), kept
    under bench/out/pycache/ (PYTHONPYCACHEPREFIX), not in the source trees; False: none are
    written (the libraries' installed ones are still read), so every tapeplan module is compiled
    from source; None: the environment's choice."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    if bytecode is True:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(ROOT / "bench" / "out" / "pycache")
    elif bytecode is False:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    return env
