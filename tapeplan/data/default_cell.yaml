# The default work cell (mm, degrees). Only the draping roll is read so far.
roll:
  radius: 25              # mm, outer radius of the compliant roll
  length: 60              # mm, axial length of the roll
  layer_thickness: 5      # mm, compliant layer on the roll's core
  layer_stiffness: 1.5    # N/mm per mm of axial contact length
