"""Unit conversions every layer shares: the geometry is in mm, the robot and its control in SI.

A path-coordinate vector ξ (ξ1–ξ3 lengths, ξ4–ξ6 a rotation vector in rad) is written in
mm and rad and computed with in m and rad; these are its element-wise scales.
"""

import numpy as np

#: m → mm for ξ1–ξ3 (ξ4–ξ6 stay rad): multiply a (…, 6) array by it.
XI_M_TO_MM = np.array([1000.0, 1000.0, 1000.0, 1.0, 1.0, 1.0])
#: mm → m for ξ1–ξ3 (ξ4–ξ6 stay rad): multiply a (…, 6) array by it.
XI_MM_TO_M = np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0])
