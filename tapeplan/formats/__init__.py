"""formats — every file tapeplan reads or writes, and nothing else.

Tape files (YAML, DXF/SVG paths and outlines) and cell files (YAML, mm and degrees) in; meshes
in (STL, OBJ, PLY, GLB, STEP, with units); the CSV and JSON documents the verbs write, each
layout written and read back by one spec (path.csv, frames.csv, path.json, plan.json and its
CSVs, sim.json, sim.csv); cut outlines out (DXF/SVG); atomic writes and input digests.

Files people write are in mm and degrees; machine outputs in mm, rad, N, N·m, s, as their
headers say.  May import: base, ``geometry``, ``path``, ``robot`` (the records it reads into and
writes from).
"""
