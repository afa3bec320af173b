"""MJCF names -> ids and index arrays, resolved once per model.

Nothing else in the package holds a numeric id or a `qpos[7:]`-style slice: it asks the
`Robot` built here, which reads every index from the compiled model by name.
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

SIDES = ("right", "left")  # order of legs everywhere: feet, contacts, swing indicators
JOINTS_PER_LEG = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
JOINT_NAMES = tuple(f"{s}_{j}" for s in SIDES for j in JOINTS_PER_LEG)
SOLE_CORNERS = ("front_left", "front_right", "back_left", "back_right")
SOLE_NAMES = tuple(f"{s}_sole_{c}" for s in SIDES for c in SOLE_CORNERS)
FOOT_BODIES = tuple(f"{s}_foot" for s in SIDES)  # each holds its foot box and four soles
BASE_BODY = "base"
ROOT_JOINT = "root"
TERRAIN_GEOM = "terrain"
TERRAIN_HFIELD = "terrain"
# Visual geoms of each leg whose long axis is probed against the terrain (the soles alone
# collide): a thigh, shank or foot box with its axis inside the ground is a fall
# (TerminationConfig.leg_in_terrain).
LEG_PROBE_GEOMS = tuple(f"{s}_{part}" for s in SIDES for part in ("thigh", "shank", "foot"))
# m between probe points along an axis: half the thinnest terrain feature a leg could pass
# through (a hurdle bar is 8 cm thick along the path), so a leg crossing one has a point in it.
PROBE_SPACING = 0.04


def model_dir(override: str = "") -> pathlib.Path:
    """The folder holding scene.xml and biped.xml."""
    if override:
        return pathlib.Path(override)
    return pathlib.Path(__file__).resolve().parent.parent / "models" / "mjcf"


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ValueError(f"the model has no {kind.name[6:].lower()} named {name!r}")
    return i


def probe_points(model: mujoco.MjModel, names: tuple[str, ...] = LEG_PROBE_GEOMS,
                 spacing: float = PROBE_SPACING) -> tuple[np.ndarray, np.ndarray]:
    """Points at most `spacing` apart along the long axis of each named geom, end to end.

    A capsule's or cylinder's axis is its frame's z (half-length size[1]); a box's is its
    longest half-extent. Returns the geom id of each point and the point in that geom's frame;
    `sensing.probe_world` places them. The axis lies a radius (a half-thickness) inside the
    geom's surface, so an axis point below the ground is a geom deep in it, never a graze.
    """
    ids, local = [], []
    for name in names:
        g = _id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        size, kind = model.geom_size[g], int(model.geom_type[g])
        if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
            axis = 2
            half = size[1]
        elif kind == int(mujoco.mjtGeom.mjGEOM_BOX):
            axis = int(np.argmax(size))
            half = size[axis]
        else:
            raise ValueError(f"geom {name!r}: probe points need a capsule, cylinder or box, "
                             f"not {mujoco.mjtGeom(kind).name[7:].lower()}")
        n = int(np.ceil(2 * half / spacing)) + 1
        pts = np.zeros((n, 3))
        pts[:, axis] = np.linspace(-half, half, n)
        ids.append(np.full(n, g, np.int32))
        local.append(pts)
    return np.concatenate(ids), np.concatenate(local).astype(np.float32)


def foot_geoms(model: mujoco.MjModel) -> tuple[np.ndarray, ...]:
    """Geom ids of each foot body (FOOT_BODIES order: right, then left)."""
    bodies = [_id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in FOOT_BODIES]
    return tuple(np.flatnonzero(model.geom_bodyid == b).astype(np.int32) for b in bodies)


@dataclasses.dataclass(frozen=True)
class Robot:
    """Static index tables of the biped inside a compiled model."""

    base_body: int
    root_qpos: int  # qpos address of the free joint (xyz then quaternion wxyz)
    root_qvel: int  # qvel address of the free joint (linear world velocity then angular local)
    joint_qpos: np.ndarray  # (12,) qpos address of each hinge, in JOINT_NAMES order
    joint_qvel: np.ndarray  # (12,) qvel address
    joint_range: np.ndarray  # (12, 2) rad
    actuator: np.ndarray  # (12,) actuator id driving each joint
    torque_limit: np.ndarray  # (12,) N m, from the actuator ctrlrange
    sole_geoms: np.ndarray  # (8,) geom ids, right foot's 4 then left foot's 4
    sole_radius: float  # m
    terrain_geom: int
    thigh_length: float  # m, hip-pitch axis to knee axis
    shank_length: float  # m, knee axis to ankle axis
    ankle_height: float  # m, ankle axis above the sole
    hip_below_base: float  # m, hip-pitch axis below the base origin (standing straight)
    hip_lateral: float  # m, hip offset from the base's centre plane
    mass: float  # kg, the whole robot
    probe_geoms: np.ndarray  # (P,) geom id of each leg probe point (LEG_PROBE_GEOMS)
    probe_local: np.ndarray  # (P, 3) the point in its geom's frame, on the geom's long axis

    @property
    def leg_length(self) -> float:
        """Hip-pitch axis to sole, straight leg (m)."""
        return self.thigh_length + self.shank_length + self.ankle_height


def resolve(model: mujoco.MjModel) -> Robot:
    """Read every index the package needs from `model`, by name."""
    joints = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    actuators = [_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES]
    for a, j, name in zip(actuators, joints, JOINT_NAMES):
        if model.actuator_trnid[a, 0] != j:
            raise ValueError(f"actuator {name!r} does not drive joint {name!r}")
    soles = [_id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in SOLE_NAMES]
    root = _id(model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    base = _id(model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)

    def body_pos(name: str) -> np.ndarray:
        return model.body_pos[_id(model, mujoco.mjtObj.mjOBJ_BODY, name)]

    # Kinematic lengths of the right leg, from body offsets (the left leg mirrors it).
    shank = abs(body_pos("right_shank")[2])
    ankle = abs(body_pos("right_ankle_link")[2])
    sole_z = model.geom_pos[soles[0]][2] - model.geom_size[soles[0]][0]
    hip = abs(body_pos("right_hip_yaw_link")[2] + body_pos("right_hip_roll_link")[2]
              + body_pos("right_thigh")[2])
    probes = probe_points(model)
    return Robot(
        base_body=base,
        root_qpos=int(model.jnt_qposadr[root]),
        root_qvel=int(model.jnt_dofadr[root]),
        joint_qpos=np.array([model.jnt_qposadr[j] for j in joints], np.int32),
        joint_qvel=np.array([model.jnt_dofadr[j] for j in joints], np.int32),
        joint_range=np.array([model.jnt_range[j] for j in joints], np.float32),
        actuator=np.array(actuators, np.int32),
        torque_limit=np.array([model.actuator_ctrlrange[a, 1] for a in actuators], np.float32),
        sole_geoms=np.array(soles, np.int32),
        sole_radius=float(model.geom_size[soles[0]][0]),
        terrain_geom=_id(model, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN_GEOM),
        thigh_length=float(shank),
        shank_length=float(ankle),
        ankle_height=float(-sole_z),
        hip_below_base=float(hip),
        hip_lateral=float(abs(body_pos("right_hip_yaw_link")[1])),
        mass=float(model.body_subtreemass[base]),
        probe_geoms=probes[0],
        probe_local=probes[1],
    )
