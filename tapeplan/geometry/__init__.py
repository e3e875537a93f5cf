"""geometry — the part's surface and curves on it, in mm.

Planar tape paths (``planar``) and the 2D geometry of plotter drawings (``drawing``, ``strip``);
the triangle mesh and its repair (``mesh``, ``bvh``); the surface models a tape is mapped on,
behind one interface (``surface``; ``surface_models``: flat, the polyhedron, exact — ``flat`` —
and smooth, Phong patches on fitted normals — ``smooth_surface``, ``smooth_trace``); mapping a
tape onto the part (``mapping``: Algorithm 1, eqs. (8)–(14)) and unrolling a 3D path back into
the plane (``unroll``: Remark 3).

Units: mm, rad, 1/mm.  May import: the base modules (``tapeplan``, ``errors``, ``units``,
``small_linalg``) only — no files are read or written here (that is ``formats``).
"""
