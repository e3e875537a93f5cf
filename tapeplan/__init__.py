"""tapeplan: plan the robotic application of pre-cut adhesive tapes on freeform 3D objects.

The method follows Hartl-Nesic, Glück and Kugi, "Surface-Based Path Following Control:
Application of Curved Tapes on 3D Objects" (paper equation numbers are cited in docstrings).
"""

__version__ = "0.1.0"

#: Version of every JSON file tapeplan writes; bump on an incompatible change.
FORMAT_VERSION = 1
