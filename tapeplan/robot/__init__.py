"""robot — the cell, the KUKA LBR iiwa 14 R820 and its control, in SI units (m, rad, s, N, N·m).

The cell's records (roll, sensor, mount, obstacles, process, impedance), the robot model
(pinocchio), forward and inverse kinematics, collision, the path coordinates ξ (eqs. (22)–(32)),
following the path kinematically (Newton (39), the nullspace (36)), the phase plan and desired
trajectories, the start-pose search, time-optimal motion, the roll contact (Winkler layer) and
the closed-loop simulation (eqs. (1), (33)–(40)).

Lengths arrive from ``geometry`` and ``path`` in mm and are converted once, at the robot's
boundary (``tapeplan.units``).  May import: base, ``geometry``, ``path``.  Reads no files.
"""
