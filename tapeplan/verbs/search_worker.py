"""The start-pose search's worker processes start warm.

The fork server that the search's workers are forked from (``robot.search.worker_context``)
imports this module, and importing it evaluates candidate start poses of a tiny synthetic part
(a 200 × 200 × 20 mm box, a 40 mm straight tape on its top, the shipped cell) until one is feasible.  That loads, once
in the server, numba's compiled target and every kernel the evaluation calls, and pinocchio's
model.  Each worker forked afterwards inherits them: without this, every worker of every search
spent 2.4 s on them before its first result (2 workers were slower than 1 on the bench).  The box
is written out and handed over with its hull (itself), as the verb's process hands the workers
the part's (``SearchContext.geometry``): the server does not import trimesh (0.36 s CPU).
"""

from __future__ import annotations

import numpy as np

from tapeplan.formats.cell_file import load_cell
from tapeplan.geometry.mesh import prepare_mesh
from tapeplan.path.controller_path import controller_path
from tapeplan.robot.collision import part_geometry
from tapeplan.robot.model import load_robot
from tapeplan.robot.path_coordinates import path_table
from tapeplan.robot.search import SearchGrid, candidates, evaluate, make_context


def box(extents) -> tuple[np.ndarray, np.ndarray]:
    """A closed box centred on the origin: vertices (8, 3) in the extents' units, faces (12, 3)
    counter-clockwise seen from outside."""
    corners = (np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
               * (0.5 * np.asarray(extents, dtype=float)))
    faces = np.array([[1, 3, 0], [4, 1, 0], [0, 3, 2], [2, 4, 0], [1, 7, 3], [5, 1, 4], [5, 7, 1], [3, 7, 2],
                      [6, 4, 2], [2, 7, 6], [6, 5, 4], [7, 5, 6]], dtype=np.int64)
    return corners, faces


def warm_up(max_candidates: int = 64) -> None:
    """Evaluate candidates of a synthetic plate until one is feasible (or ``max_candidates``)."""
    vertices, faces = box((200.0, 200.0, 20.0))  # closed: its mass properties are defined
    mesh = prepare_mesh(vertices + [0.0, 0.0, 10.0], faces)
    p = np.linspace(0.0, 40.0, 11)
    points = np.column_stack((p - 20.0, np.zeros_like(p), np.full_like(p, 20.0)))
    table = path_table(controller_path(p, points, np.tile([0.0, 0.0, 1.0], (len(p), 1))))
    ctx = make_context(load_robot(), load_cell(), table, mesh)
    ctx.part_geometry = part_geometry(mesh, clustered=True, hull=(mesh.vertices / 1000.0, mesh.faces))
    for cand in candidates(SearchGrid())[:max_candidates]:
        if evaluate(ctx, cand).feasible:
            return


warm_up()
