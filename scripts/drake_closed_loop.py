"""A plan's closed loop in Drake against tapeplan's own simulation (issue 23 point 2).

The same plan runs in tapeplan (``trials.run_trial``: pinocchio's dynamics (1), semi-implicit
Euler at Ts, the roll's contact of robot/contact.py) and in Drake: a continuous MultibodyPlant
from the same URDF (scripts/drake_rigid_body.py's: rotor inertias on joint actuators, the
payload welded to the flange) integrated by Drake's own integrator, with tapeplan's controller
in the loop as a LeafSystem: at every Ts it takes Drake's q, q̇ (and, with Drake's contact, the
contact's wrench and generalized force), runs tapeplan's step on them
(``simulation.prepare_simulation`` / ``SimSteps.advance``: the controller (33), (35), (36), the
torque limits, on the realistic plant the torque loop and the joint torque sensors) and holds
its torque on the plant's actuation input for the step, as tapeplan's plant holds τ over Ts.

The contact (``--contact``):

- ``drake`` (default): the part (its mesh, welded to the flange at the plan's mount — the true
  one on the realistic plant) and the roll (a cylinder at the cell's roll pose, its radius and
  length) are SceneGraph geometry, and Drake's hydroelastic contact pushes them apart.  The
  roll is compliant-hydroelastic: Drake's pressure in a cylinder is p = E·e(x), e = d(x)/H,
  d the depth below its surface, H = min(R, L/2) (geometry/proximity/make_cylinder_field.h);
  tapeplan's layer presses with p = k_w·d (contact.py, Winkler), so E = k_w·H
  (``hydroelastic_modulus``: 0.3 N/mm³ × 19 mm = 5.7 MPa on the default cell) gives the same
  pressure at every depth.  The part is rigid-hydroelastic from its mesh.  The layer's damping:
  tapeplan's is Kelvin–Voigt, p = k_w d + c_w ḋ; Drake's is Hunt–Crossley, p = E e (1 + d_HC ḋ),
  so over a patch pressed with a uniform ḋ tapeplan's damping force is c_w ḋ A and Drake's
  d_HC ḋ F: d_HC = c_w A / F at the process press (``hunt_crossley_dissipation``; A = 2bL the
  flat part's patch at ``press_depth``) — the same damping at the process force, more in a
  deeper press, less in a shallower one.  Friction: tapeplan's roll turns freely and its only
  tangential force is the rolling resistance μ_r F_n (0 on the default cell), none along the
  axis; Drake's contact is frictionless (μ = 0 on both geometries): the same for μ_r = 0; for
  μ_r > 0 Drake lacks the rolling resistance (the script says so).  What stays different, by
  construction: Drake's roll is its tetrahedral mesh (a prism of polygonal cross-section,
  ``--roll-resolution-mm`` its edge; the pressure linear within each tetrahedron) and its
  pressure pushes along the part's face normals, tapeplan's along the roll's radius.
  ``static_press_check`` measures what that makes of a flat plate's press: Drake's force against
  tapeplan's at the same depths, printed before the runs.
  The crop (``--crop-margin-mm``, 5 by default; ``--no-crop`` the whole mesh): Drake gets only
  the part's faces that come within the margin of the roll's solid cylinder at some logged state
  of tapeplan's run of the same plant (a face is dropped when its centroid's distance to the
  cylinder less its centroid-to-vertex reach exceeds the margin at every logged state, a lower
  bound of its distance, ``crop_to_roll``); the roll moves less than the margin between logged
  states (asserted, ``largest_move``) and after Drake's run no dropped face reaches the roll at
  Drake's logged states either (asserted, ``check_crop``), so the crop cannot change Drake's
  contact.  On dome-straight's first 2.5 s (ideal plant) a step cost 4.13 ms uncropped (8.06 ms
  in the application), 3.38 ms cropped (7.01 ms): the cost in contact is Drake's intersection of
  the faces in contact with the roll's tetrahedra, which the crop leaves.
- ``tapeplan``: tapeplan's own contact (the part where Drake's q puts it) applied in Drake as an
  external spatial force on the flange at the part's origin O, held over the step as τ_e is in
  tapeplan: only the dynamics and the integration are compared.

With Drake's contact, tapeplan's contact is also evaluated at Drake's state (every logged step,
the part where Drake's q puts it): the difference of the two at the same state is the contact
model's, which separates it from what the dynamics made of it.

The plant (``--plant``, both by default):

- ``ideal``: the controller's own model, no mount error (``plant_errors.IDEAL``);
- ``realistic``: ``plant_errors.REALISTIC`` with the part mounted off by
  ``REALISTIC_OBJECT_OFFSET_MM`` / ``REALISTIC_OBJECT_TILT_DEG`` and seed 0 — what ``tapeplan
  simulate`` runs.  The values are tapeplan's records, not copied: Drake's plant gets the true
  payload (``Plant.payload_rows``' true row: 5 % heavier, its centre off), the true rotor
  inertias (the model's armature as torque feedback leaves it, B/(1 + K_T), times 1 + the
  rotor-inertia error), the part at its true mount; the controller side — the command's
  delay line and lag, the joint torque sensors with their noise (the same seed) and offsets,
  the τ_e estimate from them with its tare and filter — is tapeplan's step itself, which also
  evaluates the joints' friction (Stürz 2017's link-side table, felt in full; the drives'
  share K_T-reduced) at the step's q̇.  Drake gets, as actuation held over the step, what
  tapeplan's realistic plant puts on the links: the delayed command less the friction torques
  and the sensors' offset and noise passed on by the torque loop (``_applied_torque``) — the
  joint friction enters Drake as explicit actuation at the step's start, as it does in tapeplan.
  The joint torque sensors' reading is tapeplan's step's, formed from the acceleration of
  its model at Drake's state and Drake's contact τ_e (the same to rounding as Drake's with the
  same integrator).

Integrators (``--integrator``, several allowed): ``semi_explicit_euler`` at Ts fixed — Drake's
symplectic Euler, tapeplan's own scheme (the difference is the dynamics and the contact model)
— and ``runge_kutta3`` with error control (``--accuracy``) and steps of at most Ts (the
integration as well).

Every run logs the same quantities (every LOG_EVERY-th step, at the step's start); the script
prints per run the application's max |e1|, |e2| (mm), the settled normal force, the largest
tangential forces and contact torques in C(p*), the largest |τ|/τ_max and |τ|, and the largest
differences from tapeplan's run over the whole plan, with the tolerances 0.05 mm (e1, e2) and
5 % of the target force.

Needs the ``validate`` extra (``pip install -e '.[validate]'``: drake).
Run: python scripts/drake_closed_loop.py PLAN_DIR [--contact drake|tapeplan]
         [--plant ideal realistic realistic-frictionless] [--integrator semi_explicit_euler runge_kutta3]
         [--accuracy 1e-6] [--seconds T] [--roll-resolution-mm 0.5] [--no-damping] [--press-check]
         [--crop-margin-mm 5] [--no-crop]
   (PLAN_DIR: a plan of tapeplan startpose; ``realistic-frictionless``: the realistic plant without the
   joints' friction and the controller's model of it; ``--no-damping``: both layers undamped)
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from numba import njit

from drake_rigid_body import JOINTS
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import resolve_mesh
from tapeplan.formats.plan_document import read_plan, read_trajectory
from tapeplan.robot.contact import RollContact, contact_wrench, press_depth, surface_triangles
from tapeplan.robot.model import FLANGE, GEAR_RATIO, URDF
from tapeplan.robot.plan import payload_mass_com
from tapeplan.robot.plant_errors import IDEAL, REALISTIC, REALISTIC_OBJECT_OFFSET_MM, REALISTIC_OBJECT_TILT_DEG
from tapeplan.robot.simulation import LOG_EVERY, SimOptions, SimSteps, perturbed_setup, prepare_simulation
from tapeplan.robot.trials import FORCE_SETTLE_S, bound_margins, phase_report, run_trial, trial_plant
from tapeplan.verbs.simulate import plan_trial_bench

TOL_E_MM = 0.05
TOL_FORCE = 0.05  # of the target normal force
SEED = 0  # simulate's default seed
#: The plants (``--plant``): their errors and whether the part is mounted off (the realistic
#: default's offset and tilt); ``realistic-frictionless`` is the realistic one without the joints'
#: friction (nor the controller's model of it): the friction's share of the margins.
PLANTS = {"ideal": (IDEAL, False), "realistic": (REALISTIC, True),
          "realistic-frictionless": (replace(REALISTIC, link_friction=None, friction_model=None), True)}


def truncated(trajectory, seconds: float | None):
    """The desired trajectory up to ``seconds`` (all of it when None)."""
    if seconds is None:
        return trajectory
    keep = trajectory.t <= seconds + 1e-12
    return replace(trajectory, **{name: getattr(trajectory, name)[keep] for name in ("t", "phase", "xi", "dxi",
                                                                                     "ddxi")})


# -- the contact's parameters ----------------------------------------------------------------

def hydroelastic_modulus(roll: RollContact) -> float:
    """E (Pa) of a compliant-hydroelastic cylinder pressing as tapeplan's layer: Drake's
    p = E·d/H with H = min(R, L/2), tapeplan's p = k_w·d, so E = k_w·H."""
    return roll.stiffness * min(roll.radius, 0.5 * roll.length)


def hunt_crossley_dissipation(roll: RollContact, force_n: float) -> float:
    """d_HC (s/m) giving Drake's Hunt–Crossley damping d_HC ḋ F the Kelvin–Voigt damping c_w ḋ A
    of tapeplan's layer over a flat part's patch pressed with ``force_n`` (A = 2bL)."""
    depth = press_depth(roll, force_n)
    half_width = math.sqrt(roll.radius ** 2 - (roll.radius - depth) ** 2)
    return roll.damping * 2.0 * half_width * roll.length / force_n


def plate_force_closed_form(roll: RollContact, depth: float) -> float:
    """A flat part pressed ``depth`` (m) over the roll's length: F = 2kLh(R asinh(b/h) − b)
    (contact.press_depth's)."""
    R, h = roll.radius, roll.radius - depth
    b = math.sqrt(R * R - h * h)
    return 2.0 * roll.stiffness * roll.length * h * (R * math.asinh(b / h) - b)


# -- Drake's plant -----------------------------------------------------------------------------

def write_obj(vertices_m: np.ndarray, faces: np.ndarray, path: Path) -> Path:
    """The part's mesh (m, in O) as an OBJ file for Drake's Mesh shape."""
    with open(path, "w") as out:
        for v in vertices_m:
            out.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
        for f in np.asarray(faces, dtype=np.int64) + 1:
            out.write(f"f {f[0]} {f[1]} {f[2]}\n")
    return path


@njit(cache=True)
def _faces_near_roll(centroids, reach, roll_in_o, radius, half_length, margin):
    """Per face: whether it can come within ``margin`` (m) of the roll's solid cylinder at any of
    the poses ``roll_in_o`` (n × 4 × 4, the roll's frame T in O, its y the axis).  A face is a
    centroid c and its reach ρ (the largest distance from c to a vertex), so its distance to the
    cylinder is at least dist(c) − ρ, dist(c) = hypot(max(r − R, 0), max(|y| − L/2, 0)) exact
    for the solid cylinder (r the distance to the axis, y along it).  Returns (near, the
    smallest lower bound over the faces not near and the poses, m)."""
    n_f, n_p = centroids.shape[0], roll_in_o.shape[0]
    near = np.zeros(n_f, dtype=np.bool_)
    closest_far = np.inf
    for i in range(n_f):
        lowest = np.inf
        for k in range(n_p):
            T = roll_in_o[k]
            d0 = centroids[i, 0] - T[0, 3]
            d1 = centroids[i, 1] - T[1, 3]
            d2 = centroids[i, 2] - T[2, 3]
            x = T[0, 0] * d0 + T[1, 0] * d1 + T[2, 0] * d2
            y = T[0, 1] * d0 + T[1, 1] * d1 + T[2, 1] * d2
            z = T[0, 2] * d0 + T[1, 2] * d1 + T[2, 2] * d2
            dr = max(math.sqrt(x * x + z * z) - radius, 0.0)
            da = max(abs(y) - half_length, 0.0)
            bound = math.sqrt(dr * dr + da * da) - reach[i]
            if bound < lowest:
                lowest = bound
            if bound <= margin:
                near[i] = True
                break
        if not near[i] and lowest < closest_far:
            closest_far = lowest
    return near, closest_far


def roll_poses_in_part(robot, q_rows: np.ndarray, object_in_flange: np.ndarray, tool_in_base: np.ndarray):
    """The roll's frame T in the part's frame O at each row of joint angles (n × 4 × 4)."""
    from tapeplan.robot.model import flange_pose

    data = robot.model.createData()
    T_in_B = np.asarray(tool_in_base, dtype=float)
    X_FO = np.asarray(object_in_flange, dtype=float)
    return np.ascontiguousarray([np.linalg.inv(flange_pose(robot, q, data) @ X_FO) @ T_in_B for q in q_rows])


def face_centroids_reach(vertices: np.ndarray, faces: np.ndarray):
    """Each face's centroid and the largest distance from it to the face's vertices (m)."""
    corners = vertices[faces]
    centroids = corners.mean(axis=1)
    reach = np.linalg.norm(corners - centroids[:, None, :], axis=2).max(axis=1)
    return np.ascontiguousarray(centroids), np.ascontiguousarray(reach)


def crop_to_roll(vertices_m: np.ndarray, faces: np.ndarray, roll: RollContact, roll_in_o: np.ndarray,
                 margin_m: float):
    """The part's faces that can come within ``margin_m`` of the roll at the poses ``roll_in_o``
    (the only ones Drake's contact can use there: the rest are farther than the margin at every
    pose).  Returns the kept faces' indices and the smallest distance bound of the others (m)."""
    centroids, reach = face_centroids_reach(vertices_m, faces)
    near, closest = _faces_near_roll(centroids, reach, roll_in_o, roll.radius, 0.5 * roll.length, margin_m)
    return np.flatnonzero(near), closest


def largest_move(roll: RollContact, roll_in_o: np.ndarray) -> float:
    """The largest distance any point of the roll's solid moves in O between consecutive poses
    (m): a rigid motion's displacement is affine in the point, so its largest over the roll's
    bounding box is at one of the box's corners."""
    R, h = roll.radius, 0.5 * roll.length
    corners = np.array([[x, y, z, 1.0] for x in (-R, R) for y in (-h, h) for z in (-R, R)]).T
    points = roll_in_o @ corners  # n × 4 × 8
    return float(np.linalg.norm(np.diff(points[:, :3, :], axis=0), axis=1).max()) if len(roll_in_o) > 1 else 0.0


def check_crop(vertices_m, faces, kept, roll: RollContact, roll_in_o: np.ndarray, what: str) -> float:
    """Assert that no cropped-away face comes within 0 of the roll at the poses (another run's
    states): returns the smallest distance bound of the cropped-away faces there (m)."""
    away = np.setdiff1d(np.arange(len(faces)), kept)
    if not len(away):
        return float("inf")
    centroids, reach = face_centroids_reach(vertices_m, faces[away])
    near, closest = _faces_near_roll(centroids, reach, roll_in_o, roll.radius, 0.5 * roll.length, 0.0)
    assert not near.any(), f"{near.sum()} cropped-away faces of the part touch the roll at {what}'s states"
    return float(closest)


def roll_in_world(tool_in_base: np.ndarray) -> np.ndarray:
    """The pose of Drake's Cylinder (its axis its z) as the roll: T's y is the roll's axis."""
    turn = np.eye(4)
    turn[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # R_x(−90°): z → y
    return np.asarray(tool_in_base, dtype=float) @ turn


def roll_properties(roll: RollContact, force_n: float, resolution_m: float):
    from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, ProximityProperties
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    AddCompliantHydroelasticProperties(resolution_m, hydroelastic_modulus(roll), props)
    AddContactMaterial(dissipation=hunt_crossley_dissipation(roll, force_n), friction=CoulombFriction(0.0, 0.0),
                       properties=props)
    return props


def rigid_properties():
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties, ProximityProperties
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    AddRigidHydroelasticProperties(props)
    AddContactMaterial(friction=CoulombFriction(0.0, 0.0), properties=props)
    return props


def drake_cell(builder, gravity: np.ndarray, payloads: list, reflected_rotor: np.ndarray, contact=None):
    """The arm in a continuous MultibodyPlant with its SceneGraph: the URDF, an actuator per
    joint with the rotor inertia reflected to ``reflected_rotor`` (kg·m²), the point masses
    ``payloads`` [(kg, centre in the flange frame m)] welded to the flange, gravity; with
    ``contact`` = (RollContact, target force N, roll resolution m, roll pose in the world, part
    OBJ file, part pose in the flange) the roll and the part as hydroelastic geometry (the URDF's
    own collision shapes filtered out).  Returns the plant, the scene graph, the part's geometry."""
    from pydrake.geometry import CollisionFilterDeclaration, Cylinder, GeometrySet, Mesh
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel
    from pydrake.multibody.tree import SpatialInertia, UnitInertia

    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    (instance,) = Parser(plant).AddModels(str(URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("link_0", instance))
    for name, reflected, ratio in zip(JOINTS, reflected_rotor, GEAR_RATIO):
        actuator = plant.AddJointActuator(name, plant.GetJointByName(name, instance))
        actuator.set_default_rotor_inertia(float(reflected) / float(ratio) ** 2)
        actuator.set_default_gear_ratio(float(ratio))
    flange = plant.GetBodyByName(FLANGE, instance)
    for i, (mass, com) in enumerate(payloads):
        body = plant.AddRigidBody(f"payload{i}", instance, SpatialInertia(mass, np.zeros(3), UnitInertia(0, 0, 0)))
        plant.WeldFrames(flange.body_frame(), body.body_frame(), RigidTransform(np.asarray(com, dtype=float)))
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(gravity, dtype=float))
    part = roll_id = None
    robot_geometry = [g for b in plant.GetBodyIndices(instance) for g in plant.GetCollisionGeometriesForBody(
        plant.get_body(b))]
    if contact is not None:
        roll, force_n, resolution, X_WR, obj, X_FO = contact
        plant.set_contact_model(ContactModel.kHydroelastic)
        roll_id = plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(X_WR),
                                                  Cylinder(roll.radius, roll.length), "roll",
                                                  roll_properties(roll, force_n, resolution))
        part = plant.RegisterCollisionGeometry(flange, RigidTransform(X_FO), Mesh(str(obj)), "part",
                                               rigid_properties())
    plant.Finalize()
    if robot_geometry:
        # the URDF's links touch nothing here: only the part and the roll are in contact
        links = GeometrySet(robot_geometry)
        declaration = CollisionFilterDeclaration().ExcludeWithin(links)
        if part is not None:
            declaration.ExcludeBetween(links, GeometrySet([part, roll_id]))
        scene_graph.collision_filter_manager().Apply(declaration)
    return plant, scene_graph, part


# -- reading Drake's contact -------------------------------------------------------------------

def pressure_integral(surface) -> float:
    """∫p dA over a hydroelastic contact surface (N): its pressure is linear over each face, so
    each face's area times the pressure at its centroid."""
    if surface.is_triangle():
        mesh, field = surface.tri_mesh_W(), surface.tri_e_MN()
    else:
        mesh, field = surface.poly_mesh_W(), surface.poly_e_MN()
    return sum(mesh.area(e) * field.EvaluateCartesian(e, mesh.element_centroid(e)) for e in range(mesh.num_elements()))


def part_wrench(results, part_id, X_WO) -> np.ndarray:
    """The roll's wrench on the part from Drake's contact results: force and moment about O's
    origin, in O (6)."""
    f_w, m_w = np.zeros(3), np.zeros(3)
    p_WO, R_WO = X_WO.translation(), X_WO.rotation().matrix()
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        F = info.F_Ac_W()  # on body A, of geometry M, at the surface's centroid
        sign = 1.0 if surface.id_M() == part_id else -1.0
        f, m = sign * F.translational(), sign * F.rotational()
        f_w += f
        m_w += m + np.cross(surface.centroid() - p_WO, f)
    return np.concatenate([R_WO.T @ f_w, R_WO.T @ m_w])


def part_pose_velocity(plant, context, flange, X_FO):
    """X_WO and O's origin's velocity and angular velocity in O."""
    from pydrake.math import RigidTransform

    X_WF = plant.EvalBodyPoseInWorld(context, flange)
    X_WO = X_WF @ RigidTransform(X_FO)
    V = plant.EvalBodySpatialVelocityInWorld(context, flange)
    w, v_f = V.rotational(), V.translational()
    v_o = v_f + np.cross(w, X_WO.translation() - X_WF.translation())
    R = X_WO.rotation().matrix()
    return X_WO, R.T @ v_o, R.T @ w


@njit(cache=True)
def _set_contact(sim, wrench, tau_e):
    """The roll's wrench on the part (f, m in O about O) and τ_e into the step's fields (the step
    with SimOptions.contact false leaves them as set)."""
    for i in range(6):
        sim.wrench[i] = wrench[i]
    for i in range(7):
        sim.tau_e[i] = tau_e[i]


@njit(cache=True)
def _applied_torque(sim, k, out):
    """What tapeplan's realistic plant (simulation._realistic_plant) puts on the links at step k
    besides τ_e: the command through the delay line and lag less the drives' friction felt, the
    sensors' offset and noise the torque loop passes on and the link friction."""
    for j in range(7):
        a = sim.tau_joint[j] - sim.friction_felt * sim.tau_f[j] - sim.loop_share * (sim.tau_offset[j]
                                                                                     + sim.tau_noise[k, j])
        if sim.has_link_friction:
            a -= sim.tau_fl[j]
        out[j] = a


@njit(cache=True)
def _is_realistic(sim):
    return sim.realistic


# -- the loop ----------------------------------------------------------------------------------

def controller_system(steps: SimSteps, plant, flange, X_FO: np.ndarray, mode: str, part_id, bench):
    """The LeafSystem running tapeplan's step every Ts on Drake's state: output 0 the torque on
    the joints (N·m), output 1 (``tapeplan`` contact) the roll's wrench as an
    ExternallyAppliedSpatialForce on the flange at O.  With Drake's contact it reads the contact
    results and generalized contact forces, and logs tapeplan's contact at the same state."""
    from pydrake.common.value import AbstractValue
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ContactResults, ExternallyAppliedSpatialForce
    from pydrake.systems.framework import BasicVector, LeafSystem

    Ts = float(steps.t[1] - steps.t[0])
    n = len(steps.t)
    p_FO = np.asarray(X_FO, dtype=float)[:3, 3]
    realistic = bool(_is_realistic(steps.sim))
    n_log = len(steps.log.t)
    same_state = {"drake": np.zeros((n_log, 7)), "tapeplan": np.zeros((n_log, 7))}  # f, m in O; F_n
    roll, tris = bench.contact.roll, bench.contact.triangles_o
    T_in_B = np.asarray(bench_true_tool(bench))
    applied = np.zeros(7)
    plant_context_of = plant.GetMyContextFromRoot

    class TapeplanController(LeafSystem):
        def __init__(self):
            super().__init__()
            self.x_in = self.DeclareVectorInputPort("x", 14)
            if mode == "drake":
                self.results_in = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
                self.tau_e_in = self.DeclareVectorInputPort("tau_contact", 7)
            # τ (7), then the spatial force on the flange at O in the world: moment (3), force (3)
            self.xd = self.DeclareDiscreteState(13)
            self.DeclarePeriodicDiscreteUpdateEvent(Ts, 0.0, self.update)
            self.DeclareVectorOutputPort("tau", BasicVector(7), self.tau_out,
                                         prerequisites_of_calc={self.xd_ticket()})
            self.DeclareAbstractOutputPort("contact", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                           self.force_out, prerequisites_of_calc={self.xd_ticket()})
            self.steps_done = 0
            self.root = None
            self.step_clock = np.zeros(n + 1)  # perf_counter at each step's update (s)

        def update(self, context, discrete_state):
            k = int(round(context.get_time() / Ts))
            if k >= n:  # (past the plan's last step: hold)
                return
            self.step_clock[k] = time.perf_counter()
            x = self.x_in.Eval(context)
            steps.q[:], steps.v[:] = x[:7], x[7:]
            logged = k % LOG_EVERY == 0
            if mode == "drake":
                pc = plant_context_of(self.root)
                X_WO, v_o, w_o = part_pose_velocity(plant, pc, flange, X_FO)
                wrench = part_wrench(self.results_in.Eval(context), part_id, X_WO)
                # F_n as the force's size: frictionless, it is the pressure's resultant (tapeplan's
                # Σ p·A is it within the patch's curvature, cos of at most b/R ≈ 5°)
                normal = float(np.linalg.norm(wrench[:3]))
                _set_contact(steps.sim, wrench, np.asarray(self.tau_e_in.Eval(context)))
                if logged:
                    li = k // LOG_EVERY
                    T_ot = np.linalg.inv(X_WO.GetAsMatrix4()) @ T_in_B
                    f, m, fn, _ = contact_wrench(roll, tris, T_ot, v_o, w_o)
                    same_state["drake"][li] = [*wrench, normal]
                    same_state["tapeplan"][li] = [*f, *m, np.linalg.norm(f)]
            steps.advance(k)
            if mode == "drake" and logged:
                steps.log.normal[k // LOG_EVERY] = normal
            self.steps_done += 1
            tau, w = steps.outputs()  # w: f, m in O about O
            if realistic:
                _applied_torque(steps.sim, k, applied)
                tau = applied.copy()
            T_bo = steps.flange_pose() @ X_FO
            R = T_bo[:3, :3]
            discrete_state.get_mutable_vector(0).SetFromVector(np.concatenate([tau, R @ w[3:], R @ w[:3]]))

        def tau_out(self, context, output):
            output.SetFromVector(context.get_discrete_state(0).get_value()[:7])

        def force_out(self, context, output):
            z = context.get_discrete_state(0).get_value()
            force = ExternallyAppliedSpatialForce()
            force.body_index = flange.index()
            force.p_BoBq_B = p_FO
            force.F_Bq_W = SpatialForce(z[7:10], z[10:13])
            output.set_value([force])

    system = TapeplanController()
    system.same_state = same_state
    return system


def bench_true_tool(bench):
    """T (the roll's frame) in the base: the same for the true and nominal setups (the mount's
    error moves the part on the flange, not the roll)."""
    return bench.setup.tool_in_base


def plant_values(bench, errors, offset_m, tilt_rad):
    """The plant tapeplan runs (trials.trial_plant) and what Drake's needs of it: the payload's
    point masses, the rotor inertias reflected (kg·m²) and the part's true pose on the flange."""
    true_setup = perturbed_setup(bench.setup, offset_m, tilt_rad)
    plant = trial_plant(bench, true_setup, errors)
    rows = np.asarray(plant.payload_rows).reshape(-1, 5)
    if len(rows):
        payloads = [(float(r[1]), r[2:5]) for r in rows if r[0] > 0]
    else:
        payloads = [payload_mass_com(bench.cell, bench.setup)]
    armature = np.array(plant.model.armature, dtype=float)
    reflected = armature / (1.0 + errors.torque_feedback_gain) * (1.0 + np.asarray(errors.rotor_inertia_error))
    return plant, payloads, reflected, true_setup.object_in_flange


def run_in_drake(bench, trajectory, errors, offset_m, tilt_rad, integrator: str, accuracy: float, mode: str,
                 part_obj: Path | None, resolution_m: float):
    """The plan's closed loop in Drake (module docstring): its SimLog, the largest |τ|/τ_max
    of the commands, the wall time (s) and the contact evaluated both ways at Drake's state."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
    from pydrake.systems.framework import DiagramBuilder

    tp_plant, payloads, reflected, X_FO = plant_values(bench, errors, offset_m, tilt_rad)
    roll = bench.contact.roll
    contact = None
    if mode == "drake":
        contact = (roll, bench.cell.process.normal_force_n, resolution_m, roll_in_world(bench_true_tool(bench)),
                   part_obj, X_FO)
    builder = DiagramBuilder()
    plant, scene_graph, part_id = drake_cell(builder, bench.model.gravity.linear, payloads, reflected, contact)
    steps = prepare_simulation(tp_plant, bench.controller, bench.contact, trajectory, bench.q_start,
                               SimOptions(seed=SEED, contact=mode == "tapeplan"))
    flange = plant.GetBodyByName(FLANGE)
    loop = builder.AddSystem(controller_system(steps, plant, flange, X_FO, mode, part_id, bench))
    builder.Connect(plant.get_state_output_port(), loop.get_input_port(0))
    builder.Connect(loop.get_output_port(0), plant.get_actuation_input_port())
    if mode == "drake":
        builder.Connect(plant.get_contact_results_output_port(), loop.results_in)
        builder.Connect(plant.get_generalized_contact_forces_output_port(flange.model_instance()), loop.tau_e_in)
    else:
        builder.Connect(loop.get_output_port(1), plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    loop.root = simulator.get_context()
    Ts = float(trajectory.t[1] - trajectory.t[0])
    fixed = integrator == "semi_explicit_euler"
    ApplySimulatorConfig(SimulatorConfig(integration_scheme=integrator, max_step_size=Ts, accuracy=accuracy,
                                         use_error_control=not fixed), simulator)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, bench.q_start)
    plant.SetVelocities(plant_context, np.zeros(7))
    simulator.Initialize()
    wall = time.perf_counter()
    # (the last step's update at t_{n−1}; a little past it so the event there runs)
    simulator.AdvanceTo(float(trajectory.t[-1]) + 0.5 * Ts)
    wall = time.perf_counter() - wall
    assert loop.steps_done == len(trajectory.t), (loop.steps_done, len(trajectory.t))
    # a step's cost: from its update to the next one's (Drake's integration of the step and its
    # contact, then tapeplan's controller)
    clock = loop.step_clock[:len(trajectory.t)]
    cost = np.diff(clock)
    phase = np.asarray(trajectory.phase)[:-1]
    step_cost = {"all": float(cost.mean()), "application": float(cost[phase == 2].mean()) if (phase == 2).any()
                 else float("nan")}
    return steps.log, float(steps.state[2]), wall, loop.same_state if mode == "drake" else None, step_cost


# -- the static press --------------------------------------------------------------------------

def static_press_check(roll: RollContact, force_n: float, resolution_m: float,
                       depths_m: tuple = None) -> list[tuple]:
    """A flat rigid plate (80 × 80 × 2 mm box, wider than the roll) pressed into Drake's roll
    by each depth, at rest: Drake's normal force (∫p dA and the force's component along the
    press) against tapeplan's contact on the plate's face (two triangles) and the closed form
    F = 2kLh(R asinh(b/h) − b).  Rows (depth m, Drake ∫p dA, Drake f_z, tapeplan, closed form)."""
    from pydrake.geometry import Box, Cylinder
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel
    from pydrake.multibody.tree import SpatialInertia, UnitInertia
    from pydrake.systems.framework import DiagramBuilder

    if depths_m is None:
        d0 = press_depth(roll, force_n)
        depths_m = (0.5 * d0, d0, 2.0 * d0)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.set_contact_model(ContactModel.kHydroelastic)
    # the roll's axis along y at the origin; the plate below it, its top face at z = −R + depth
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(roll_in_world(np.eye(4))),
                                    Cylinder(roll.radius, roll.length), "roll",
                                    roll_properties(roll, force_n, resolution_m))
    plate = plant.AddRigidBody("plate", SpatialInertia(1.0, np.zeros(3), UnitInertia(1e-3, 1e-3, 1e-3)))
    side, thick = 0.08, 0.002
    plant.RegisterCollisionGeometry(plate, RigidTransform(), Box(side, side, thick), "plate", rigid_properties())
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(context)
    corners = np.array([[-side / 2, -side / 2, 0.0], [side / 2, -side / 2, 0.0], [side / 2, side / 2, 0.0],
                        [-side / 2, side / 2, 0.0]])
    face = surface_triangles(corners, np.array([[0, 1, 2], [0, 2, 3]]), 1e-3)
    rows = []
    for depth in depths_m:
        top = -roll.radius + depth
        plant.SetFreeBodyPose(pc, plate, RigidTransform([0.0, 0.0, top - thick / 2]))
        results = plant.get_contact_results_output_port().Eval(pc)
        fz, normal = 0.0, 0.0
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            f = info.F_Ac_W().translational()
            fz += abs(f[2])
            normal += pressure_integral(surface)
        # tapeplan: the plate's face in O = the world, T = the roll's frame at the origin (its y the axis)
        T_ot = np.eye(4)
        T_ot[2, 3] = -top  # T's origin (the roll's axis) above the face
        _, _, fn, _ = contact_wrench(roll, face, T_ot, np.zeros(3), np.zeros(3))
        rows.append((depth, normal, fz, fn, plate_force_closed_form(roll, depth)))
    return rows


# -- reports -----------------------------------------------------------------------------------

def summary(log, robot) -> dict:
    """The application phase's values of a SimLog (trials.phase_report)."""
    a = phase_report(log, robot, robot.torque_limit)["2"]
    apply = np.asarray(log.phase) == 2
    return {"e1": a["max_abs_e1_mm"], "e2": a["max_abs_e2_mm"], "fn": a["normal_force_settled_n"],
            "ft": a["max_tangential_force_n"], "mc": a["max_torque_nm"],
            "tau": float(np.abs(np.asarray(log.tau)[apply]).max())}


def differences(a, b, target_n: float) -> dict:
    """The largest differences between two SimLogs of the same plan, sample by sample."""
    apply = np.asarray(a.phase) == 2
    # F_n as the F/T sensor reports it in C(p*) (−f_3; both runs sample it at the same steps);
    # settled: from FORCE_SETTLE_S into the application (the paper's band's window)
    dfn = np.abs(a.force_c[:, 2] - b.force_c[:, 2])
    t = np.asarray(a.t)
    settled = apply & (t >= t[apply][0] + FORCE_SETTLE_S) if apply.any() else apply
    return {"e1_mm": np.abs(a.e[:, 0] - b.e[:, 0]).max() * 1e3, "e2_mm": np.abs(a.e[:, 1] - b.e[:, 1]).max() * 1e3,
            "fn_n": dfn.max(), "fn_rel": dfn.max() / target_n, "fn_at_s": float(a.t[dfn.argmax()]),
            "fn_settled_rel": dfn[settled].max() / target_n if settled.any() else float("nan"),
            "ft_n": np.abs(a.force_c[:, :2] - b.force_c[:, :2]).max(),
            "mc_nm": np.abs(a.force_c[:, 3:] - b.force_c[:, 3:]).max(),
            "tau_nm": np.abs(a.tau - b.tau).max(), "q_rad": np.abs(a.q - b.q).max(),
            "tau_at_s": float(a.t[np.abs(a.tau - b.tau).max(axis=1).argmax()]),
            "e1_at_s": float(a.t[np.abs(a.e[:, 0] - b.e[:, 0]).argmax()]),
            "e2_at": int(np.abs(a.e[:, 1] - b.e[:, 1]).argmax())}


def patch_span(vertices_m, faces, roll: RollContact, roll_in_o: np.ndarray, sample_m: float = 2.5e-4) -> tuple:
    """The part's surface inside the roll's cylinder at one pose, along the roll's axis: its
    y range in T (m; NaN when none) — where along the roll the contact patch lies, to
    ``sample_m``.  The faces that can reach the roll are subdivided to edges of at most
    ``sample_m`` (trimesh) and their vertices tested: a CAD face of two triangles has no
    vertex inside the patch it presses."""
    import trimesh

    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    near, _ = crop_to_roll(vertices_m, faces, roll, roll_in_o[None], 0.0)
    if not len(near):
        return math.nan, math.nan
    v = (np.linalg.inv(roll_in_o) @ np.c_[vertices_m, np.ones(len(vertices_m))].T)[:3].T
    fine, _ = trimesh.remesh.subdivide_to_size(v, faces[near], max_edge=sample_m, max_iter=30)
    inside = (np.hypot(fine[:, 0], fine[:, 2]) < roll.radius) & (np.abs(fine[:, 1]) <= 0.5 * roll.length)
    return (float(fine[inside, 1].min()), float(fine[inside, 1].max())) if inside.any() else (math.nan, math.nan)


def same_state_difference(same: dict, log, target_n: float) -> dict:
    """Drake's contact against tapeplan's at Drake's state, over the application (from
    FORCE_SETTLE_S in, past the first touch): the largest |ΔF_n| (F_n = |f|; N, and of the
    target), the mean ΔF_n (N, and of F_n), the largest |Δf| and |Δm| (in O about O)."""
    t_log, apply = np.asarray(log.t), np.asarray(log.phase) == 2
    apply = apply & (t_log >= t_log[apply][0] + FORCE_SETTLE_S)
    d, t = same["drake"][apply], same["tapeplan"][apply]
    dn = d[:, 6] - t[:, 6]
    return {"fn_max": float(np.abs(dn).max()), "fn_rel": float(np.abs(dn).max() / target_n),
            "fn_mean": float(dn.mean()), "fn_mean_rel": float(dn.mean() / np.mean(t[:, 6])),
            "f": float(np.abs(d[:, :3] - t[:, :3]).max()), "m": float(np.abs(d[:, 3:6] - t[:, 3:6]).max())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plan_dir", type=Path)
    parser.add_argument("--contact", choices=("drake", "tapeplan"), default="drake")
    parser.add_argument("--plant", nargs="+", choices=tuple(PLANTS), default=["ideal", "realistic"])
    parser.add_argument("--integrator", nargs="+", default=["semi_explicit_euler"])
    parser.add_argument("--accuracy", type=float, default=1e-6, help="error-controlled integrators' accuracy")
    parser.add_argument("--seconds", type=float, help="only the plan's first SECONDS")
    parser.add_argument("--roll-resolution-mm", type=float, default=0.5,
                        help="edge of Drake's tetrahedral mesh of the roll (its cross-section's polygon)")
    parser.add_argument("--press-check", action="store_true", help="only the static press check")
    parser.add_argument("--crop-margin-mm", type=float, default=5.0,
                        help="give Drake only the part's faces within this distance of the roll at some logged "
                             "state of tapeplan's run (checked at Drake's states after the run)")
    parser.add_argument("--no-crop", action="store_true", help="give Drake the part's whole mesh")
    parser.add_argument("--no-damping", action="store_true",
                        help="the layer without damping in both simulators (c_w = 0, d_HC = 0): what the two "
                             "damping laws make of the first touch")
    args = parser.parse_args()
    plan = read_plan(args.plan_dir)
    trajectory = truncated(read_trajectory(args.plan_dir / "trajectory.csv", plan.Ts_s), args.seconds)
    mesh_file = resolve_mesh(plan.object, args.plan_dir)
    bench = plan_trial_bench(plan, mesh_file, trajectory)
    if args.no_damping:
        bench = replace(bench, contact=replace(bench.contact, roll=replace(bench.contact.roll, damping=0.0)))
    robot, target_n, roll = bench.robot, bench.cell.process.normal_force_n, bench.contact.roll
    resolution = args.roll_resolution_mm / 1000.0
    if args.contact == "drake":
        print(f"Drake's roll: E = {hydroelastic_modulus(roll) / 1e6:.3f} MPa (k_w {roll.stiffness * 1e-9:.3g} N/mm³ × "
              f"H {min(roll.radius, 0.5 * roll.length) * 1e3:g} mm), Hunt–Crossley d = "
              f"{hunt_crossley_dissipation(roll, target_n):.2f} s/m (c_w {roll.damping * 1e-9:.3g} N·s/mm³), "
              f"tetrahedra of {args.roll_resolution_mm:g} mm, frictionless"
              + (f" — tapeplan's rolling resistance μ_r = {roll.rolling_resistance:g} NOT in Drake"
                 if roll.rolling_resistance else " (tapeplan's rolling resistance μ_r = 0: the same)"))
        print("static press of a flat plate: depth (mm) | Drake ∫p dA (N) | Drake f_z (N) | tapeplan (N) "
              "| closed form (N) | Drake / tapeplan − 1")
        for depth, normal, fz, fn, closed in static_press_check(roll, target_n, resolution):
            print(f"  {depth * 1e3:.4f} | {normal:.4f} | {fz:.4f} | {fn:.4f} | {closed:.4f} | {normal / fn - 1:+.2%}")
        if args.press_check:
            return
    part_obj = None
    tmp = tempfile.TemporaryDirectory()
    if args.contact == "drake":
        mesh = load_mesh(mesh_file, units=plan.object.units, flip_normals=plan.object.flip_normals,
                         step_tolerance_mm=plan.object.step_tolerance_mm)
        vertices_m, faces = np.asarray(mesh.vertices) / 1000.0, np.asarray(mesh.faces, dtype=np.int64)
        part_obj = write_obj(vertices_m, faces, Path(tmp.name) / "part.obj")
    margin = args.crop_margin_mm / 1000.0
    print(f"plan {args.plan_dir} ({trajectory.t[-1]:.3f} s, Ts {plan.Ts_s * 1e6:.0f} µs), contact: {args.contact}, "
          f"target force {target_n:g} N")
    rows, mounts = [], {}
    for plant_name in args.plant:
        errors, mounted_off = PLANTS[plant_name]
        offset = np.asarray(REALISTIC_OBJECT_OFFSET_MM) / 1000 if mounted_off else np.zeros(3)
        tilt = np.radians(REALISTIC_OBJECT_TILT_DEG) if mounted_off else np.zeros(3)
        mounts[plant_name] = (offset, tilt)
        bench_t = replace(bench, trajectory=trajectory)
        wall = time.perf_counter()
        log, result = run_trial(bench_t, offset, tilt, SEED, 0.0, False, errors)
        runs = {"tapeplan": (log, result.max_torque_fraction, time.perf_counter() - wall, None, None)}
        plant_obj, kept = part_obj, None
        if args.contact == "drake" and not args.no_crop:
            # the crop: Drake's contact can use only faces near the roll, so it gets those within
            # the margin of the roll at some logged state of tapeplan's run (the part at its true
            # mount); the roll moves less than the margin between logged states (asserted)
            X_FO = perturbed_setup(bench.setup, offset, tilt).object_in_flange
            poses = roll_poses_in_part(robot, log.q, X_FO, bench_true_tool(bench))
            move = largest_move(roll, poses)
            assert move < margin, (move, margin)
            kept, closest = crop_to_roll(vertices_m, faces, roll, poses, margin)
            plant_obj = write_obj(vertices_m, faces[kept], Path(tmp.name) / f"part.{plant_name}.obj")
            print(f"{plant_name}: Drake gets {len(kept)} of the part's {len(faces)} faces (those within "
                  f"{args.crop_margin_mm:g} mm of the roll at some logged state of tapeplan's run; the others at "
                  f"least {closest * 1e3:.2f} mm from it at every one; the roll moves at most {move * 1e3:.3f} mm "
                  f"between logged states)")
        for name in args.integrator:
            runs[f"drake {name}"] = run_in_drake(bench, trajectory, errors, offset, tilt, name, args.accuracy,
                                                 args.contact, plant_obj, resolution)
            cost = runs[f"drake {name}"][4]
            print(f"{plant_name}, drake {name}: a step costs {cost['all'] * 1e3:.2f} ms on average, "
                  f"{cost['application'] * 1e3:.2f} ms in the application")
            if kept is not None:
                # and at Drake's own states: no cropped-away face reaches the roll there either
                drake_poses = roll_poses_in_part(robot, runs[f"drake {name}"][0].q, X_FO, bench_true_tool(bench))
                closest_drake = check_crop(vertices_m, faces, kept, roll, drake_poses, f"drake {name}")
                print(f"  the cropped-away faces at least {closest_drake * 1e3:.2f} mm from the roll at Drake's "
                      f"logged states")
        rows.append((plant_name, runs))
    print("| plant | run | max \\|e1\\| (mm) | max \\|e2\\| (mm) | normal force settled (N) | max \\|f_t\\| (N) "
          "| max \\|m\\| in C (N·m) | max \\|τ\\| (N·m) | max \\|τ\\|/τ_max | wall (s) |")
    print("|---|---|---:|---:|---|---|---|---:|---:|---:|")
    for plant_name, runs in rows:
        for name, (log, frac, wall, _, _) in runs.items():
            s = summary(log, robot)
            fn = s["fn"]
            print(f"| {plant_name} | {name} | {s['e1']:.4f} | {s['e2']:.4f} | {fn['mean']:.3f} ({fn['min']:.3f} … "
                  f"{fn['max']:.3f}) | {s['ft'][0]:.3f}, {s['ft'][1]:.3f} | "
                  f"{', '.join(f'{x:.4f}' for x in s['mc'])} | {s['tau']:.2f} | {frac:.4f} | {wall:.1f} |")
    print()
    print("margins, the share of each bound used (trials.bound_margins): |e1|, |e2| of 1.2 mm, the settled force's "
          "excursion of the ±30 % band, tangential force of 1 N, contact torque of 0.15 N·m, joint torque of its limit")
    print("| plant | run | e1 | e2 | force band | tangential | contact torque | joint torque |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for plant_name, runs in rows:
        for name, (log, frac, _, _, _) in runs.items():
            m = bound_margins(phase_report(log, robot, robot.torque_limit), target_n, frac)
            print(f"| {plant_name} | {name} | " + " | ".join(f"{m[k]:.3f}" for k in (
                "e1", "e2", "normal_force_band", "tangential_force", "contact_torque", "joint_torque")) + " |")
    print()
    print(f"largest differences from tapeplan's run, sample by sample (tolerances {TOL_E_MM} mm on e1, e2; "
          f"{TOL_FORCE:.0%} of {target_n:g} N on the force):")
    spans = []
    print("| plant | run | Δe1 (mm) | Δe2 (mm) | ΔF_n (N) | ΔF_n / target | at (s) | settled ΔF_n / target "
          "| Δf_t (N) | Δm (N·m) | Δτ (N·m) | Δq (rad) | Δe1, Δτ largest at (s) | within (settled) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|")
    for plant_name, runs in rows:
        ours = runs["tapeplan"][0]
        for name, (log, _, _, _, _) in runs.items():
            if name == "tapeplan":
                continue
            d = differences(ours, log, target_n)
            ok = d["e1_mm"] <= TOL_E_MM and d["e2_mm"] <= TOL_E_MM and d["fn_rel"] <= TOL_FORCE
            ok_settled = d["e1_mm"] <= TOL_E_MM and d["e2_mm"] <= TOL_E_MM and d["fn_settled_rel"] <= TOL_FORCE
            print(f"| {plant_name} | {name} | {d['e1_mm']:.2e} | {d['e2_mm']:.2e} | {d['fn_n']:.2e} | "
                  f"{d['fn_rel']:.2%} | {d['fn_at_s']:.3f} | {d['fn_settled_rel']:.2%} | {d['ft_n']:.2e} | "
                  f"{d['mc_nm']:.2e} | {d['tau_nm']:.2e} | {d['q_rad']:.2e} | {d['e1_at_s']:.3f}, {d['tau_at_s']:.3f} | "
                  f"{'yes' if ok else 'no'} ({'yes' if ok_settled else 'no'}) |")
            if args.contact == "drake":
                i = d["e2_at"]
                X_FO = perturbed_setup(bench.setup, *mounts[plant_name]).object_in_flange
                pose = roll_poses_in_part(robot, ours.q[i:i + 1], X_FO, bench_true_tool(bench))[0]
                y0, y1 = patch_span(vertices_m, faces, roll, pose)
                spans.append(f"  {plant_name}, {name}: Δe2 largest at {ours.t[i]:.3f} s (e2 {ours.e[i, 1] * 1e3:+.4f} / "
                             f"{log.e[i, 1] * 1e3:+.4f} mm), the part inside the roll there at y = {y0 * 1e3:.2f} … "
                             f"{y1 * 1e3:.2f} mm along its axis (its ends at ±{roll.length * 500:g} mm; tapeplan's state)")
    if spans:
        print("\n".join(spans))
    if args.contact == "drake":
        print()
        print("the contact models at the same state (Drake's, every logged step of the application): Drake's "
              "contact − tapeplan's")
        print("| plant | run | max \\|ΔF_n\\| (N) | of target | mean ΔF_n (N) | mean ΔF_n / F_n | max \\|Δf\\| (N) "
              "| max \\|Δm\\| about O (N·m) |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for plant_name, runs in rows:
            for name, (log, _, _, same, _) in runs.items():
                if same is None:
                    continue
                c = same_state_difference(same, log, target_n)
                print(f"| {plant_name} | {name} | {c['fn_max']:.3f} | {c['fn_rel']:.2%} | {c['fn_mean']:+.4f} | "
                      f"{c['fn_mean_rel']:+.2%} | {c['f']:.3f} | {c['m']:.4f} |")


if __name__ == "__main__":
    main()
