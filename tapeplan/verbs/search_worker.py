"""The start-pose search's worker processes start warm.

The fork server that the search's workers are forked from (``robot.search.worker_context``)
imports this module, and importing it evaluates candidate start poses of a tiny synthetic part
(a 200 × 200 × 20 mm box, a 40 mm straight tape on its top, the shipped cell) until one is feasible.  That loads, once
in the server, numba's compiled target and every kernel the evaluation calls, and pinocchio's
model.  Each worker forked afterwards inherits them: without this, every worker of every search
spent 2.4 s on them before its first result (2 workers were slower than 1 on the bench).
"""

from __future__ import annotations

import numpy as np
import trimesh

from tapeplan.formats.cell_file import load_cell
from tapeplan.geometry.mesh import prepare_mesh
from tapeplan.path.controller_path import controller_path
from tapeplan.robot.model import load_robot
from tapeplan.robot.path_coordinates import path_table
from tapeplan.robot.search import SearchGrid, candidates, evaluate, make_context


def warm_up(max_candidates: int = 64) -> None:
    """Evaluate candidates of a synthetic plate until one is feasible (or ``max_candidates``)."""
    box = trimesh.creation.box(extents=(200.0, 200.0, 20.0))  # closed: its mass properties are defined
    mesh = prepare_mesh(box.vertices + [0.0, 0.0, 10.0], box.faces)
    p = np.linspace(0.0, 40.0, 11)
    points = np.column_stack((p - 20.0, np.zeros_like(p), np.full_like(p, 20.0)))
    table = path_table(controller_path(p, points, np.tile([0.0, 0.0, 1.0], (len(p), 1))))
    ctx = make_context(load_robot(), load_cell(), table, mesh)
    for cand in candidates(SearchGrid())[:max_candidates]:
        if evaluate(ctx, cand).feasible:
            return


warm_up()
