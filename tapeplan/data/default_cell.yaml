# The default work cell (mm, degrees, kg, N, s), after the paper's Fig. 1: a draping roll on a
# stand in front of a table-mounted iiwa 14 R820 that holds the part on a 6-axis F/T sensor and
# presses it down onto the roll.  Drawing and field reference: docs/cell.md.
robot:
  base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}          # robot base frame B in the world W
  home: [0, -20, 0, 75, 0, -60, 0]                 # deg, parked behind the base, clear of the roll
  joint_limit_margin: 5                            # deg, kept from every joint limit
tool:                                              # tool frame T, fixed in W: its origin on the roll axis
  xyz: [600, 0, 350]                               # below the middle of the contact line, y along the
  rpy: [180, 0, 0]                                 # roll axis, z from the part into the roll (down)
roll:
  radius: 19              # mm, outer radius of the compliant roll (ξ3 = radius at first touch)
  length: 60              # mm, axial length of the roll
  layer_thickness: 6      # mm, compliant layer on the roll's rigid core
  layer_stiffness: 0.3    # N/mm³: pressure per mm of depth (Winkler; ≈ E/t, 1.5 MPa over 5 mm)
  layer_damping: 0.001    # N·s/mm³: pressure per mm/s of depth rate
  rolling_resistance: 0.0 # tangential force / normal force
sensor:                   # ATI Mini40 with adapter plates, between flange and part
  diameter: 40            # mm
  height: 12.25           # mm
  mass: 0.05              # kg
  adapter_thickness: 10   # mm, both plates together
  adapter_mass: 0.08      # kg
mount:                    # object frame O on the sensor's tool side
  xyz: [0, 0, 0]
  rpy: [0, 0, 0]
  mass: 0.3               # kg, the part
  com: [0, 0, 20]         # mm, its centre of mass in O
obstacles:                # boxes (mm, deg): size, centre and orientation in W
  - {name: table, size: [1200, 1200, 40], xyz: [300, 0, -20], rpy: [0, 0, 0]}
  - {name: wall, size: [40, 1200, 1400], xyz: [1050, 0, 700], rpy: [0, 0, 0]}
  - {name: roll stand, size: [20, 40, 305], xyz: [600, 0, 177.5], rpy: [0, 0, 0]}
process:                  # the three phases of the paper's Sec. VI
  speed: 30               # mm/s along ξ1
  approach_distance: 30   # mm, ξ3 where contact establishment starts and release ends
  contact_distance: 14    # mm, ξ3^d while the tape is applied
  approach_time: 2.0      # s, each of contact establishment and release
  ramp_time: 0.5          # s, ξ1 speeds up and slows down (C² in time)
  sample_time: 0.000125   # s, Ts of the controller
  normal_force: 3         # N, the press the application aims at (what simulate checks)
impedance:                # eq. (35), per coordinate ξ1 … ξ6, in SI (per m and per rad)
  mass: [2.0, 2.0, 2.0, 0.02, 0.02, 0.02]          # kg (ξ1–ξ3), kg·m² (ξ4–ξ6)
  damping: [80, 80, 55, 1.0, 1.0, 1.0]             # N·s/m, N·m·s/rad
  stiffness: [1500, 1500, 600, 30, 30, 30]         # N/m, N·m/rad (ξ3: 5 mm into the roll ≈ 3 N; soft, so ±1 mm of part error is ±20 %)
nullspace:                # PD law of eq. (36) on the arm's redundancy
  stiffness: 10           # 1/s²
  damping: 6              # 1/s
