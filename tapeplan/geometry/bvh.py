"""The mesh → python-fcl BVH builder, for collision tests against a part (the roll's reach, the cell)."""

from __future__ import annotations

import numpy as np


def bvh_model(vertices: np.ndarray, faces: np.ndarray):
    """python-fcl BVH of a triangle mesh (in the vertices' units)."""
    import fcl  # heavy, and only the collision checks need it

    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.ascontiguousarray(vertices, dtype=float), np.ascontiguousarray(faces, dtype=np.int32))
    model.endModel()
    return model
