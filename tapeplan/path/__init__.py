"""path — from the mapped samples to the path the controller follows, in mm.

The C³ controller path with its cumulative-quaternion normals and the parallel contact frame
(Sec. V-B, eqs. (37), (38)), κg, φ and the lateral position (eqs. (10), (11)); the tape's edges
and their strain; where the roll cannot reach or rests beside the tape (Remark 2); splitting a
tape into parts the roll can apply in one go (Remarks 1, 5); the stage that makes all of these
for ``map`` (``stage``).

Units: mm, rad.  May import: base, ``geometry``.
"""
