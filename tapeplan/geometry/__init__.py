"""geometry — the part's surface and curves on it, in mm.

Planar tape paths (``planar``), drawings of plotter files as 2D geometry, the triangle mesh and
its repair (``mesh``), the surface models a tape is mapped on (flat: the polyhedron, exact;
smooth: Phong patches on fitted normals) behind one interface, the geodesic-curvature tracers,
mapping a tape onto the part (Algorithm 1, eqs. (8)–(14)) and unrolling a 3D path back into the
plane (Remark 3).

Units: mm, rad, 1/mm.  May import: the base modules (``tapeplan``, ``errors``, ``units``,
``small_linalg``) only — no files are read or written here (that is ``formats``).
"""
