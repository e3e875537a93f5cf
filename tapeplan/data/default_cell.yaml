# The default work cell (mm, degrees), after the paper's Fig. 1: a wall-mounted draping roll
# in front of a floor-mounted iiwa 14 R820 that holds the part on a 6-axis F/T sensor.
robot:
  base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}          # robot base frame B in the world W
  joint_limit_margin: 5                            # deg, kept from every joint limit
tool:                                              # tool frame T: on the roll's contact line, y along the roll axis
  xyz: [650, 0, 550]
  rpy: [0, 0, 0]                                   # z of T points from the roll towards the part (up)
roll:
  radius: 25              # mm, outer radius of the compliant roll
  length: 60              # mm, axial length of the roll
  layer_thickness: 5      # mm, compliant layer on the roll's core
  layer_stiffness: 1.5    # N/mm per mm of axial contact length
sensor:                   # ATI Mini40 with adapter plates, between flange and part
  diameter: 40            # mm
  height: 12.25           # mm
  mass: 0.05              # kg
  adapter_thickness: 10   # mm, both plates together
  adapter_mass: 0.08      # kg
mount:                    # object frame O on the sensor's tool side
  xyz: [0, 0, 0]
  rpy: [0, 0, 0]
obstacles:                # boxes (mm, deg): size, centre and orientation in W
  - {name: table, size: [1200, 1200, 40], xyz: [300, 0, -20], rpy: [0, 0, 0]}
  - {name: wall, size: [40, 1200, 1400], xyz: [900, 0, 700], rpy: [0, 0, 0]}
  - {name: roll stand, size: [80, 120, 480], xyz: [650, 0, 285], rpy: [0, 0, 0]}
nullspace:                # PD law of eq. (36) on the arm's redundancy
  stiffness: 10           # 1/s²
  damping: 6              # 1/s
