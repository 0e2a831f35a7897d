"""Scene composition: two HSR-like robots, a table, an object and a goal marker.

The scene is composed with ``mujoco.MjSpec`` from the robot MJCF (attached twice, with
the prefixes ``r0/`` and ``r1/``) and the object catalog. Robot 0 stands on the -x side of
the table facing +x, robot 1 on the +x side facing -x; each is shifted sideways so that its
end-effector (which sits ``arm_flex``'s 0.078 m to the left of the base) lines up with the
object's long axis.

Randomization without recompiling
---------------------------------
Per episode the paper randomizes the object's shape, mass and friction and the table
height. All of it is done through model fields, never by recompiling:

* every catalog object in ``SceneConfig.objects`` contributes its geoms to one free
  ``object`` body; the episode's shape has its geoms switched on (``geom_contype``,
  ``geom_conaffinity``, visible ``geom_rgba``), the others are off (collision-free, hidden);
* the body's mass, inertia and inertial frame are set from the shape's unit-mass inertia
  (computed once per shape by MuJoCo at build time) scaled by the sampled mass;
* friction is written to the active geoms' ``geom_friction``; the object geoms carry a
  higher ``priority`` than the table and the finger pads, so MuJoCo uses exactly the
  object's friction in every contact it makes (instead of the element-wise maximum);
* the table is a static body whose ``body_pos`` sets the table-top height;
* with ``SceneConfig.family_slots`` the object body also holds the procedural family's slot geoms
  (:mod:`hybrid_transport.sim.object_family`: five boxes and a cylinder); an episode with a family instance
  switches the catalog shapes off, writes each of its pieces' size, pose, bounding sphere and box into a slot
  and its mass properties (computed analytically) into the body.

Why: a compile of this scene takes tens of milliseconds, while writing fields takes
microseconds; and all per-environment models keep one size signature, which
``mujoco.rollout`` requires to step a batch of different models in one call.

Contact settings (measured in ``tests/test_grip_physics.py``): elliptic friction cones
with ``impratio = 10`` and ``condim = 4`` on the object. With pyramidal cones or
``impratio = 1`` the soft-contact model lets a held object creep out of a parallel grip
by centimetres over seconds; the elliptic cone with a large impratio makes the friction
constraint stiff relative to the normal one, which keeps the creep to a few millimetres.
``condim = 4`` adds torsional friction so a bar held at its ends does not pivot in the
fingers.

Contact pairs (:mod:`hybrid_transport.sim.contact_pairs` lists what MuJoCo tests): the robots' geoms
(``contype = 2``, ``conaffinity = 1``) touch the floor, the table and the object, never each other. The floor
is excluded from the links listed in :data:`FLOOR_EXCLUDED_LINKS`, which cannot reach it: the base is planar
(slides in x and y, a hinge about z), so its cylinder keeps its bottom at ``0.14 - 0.12 = 0.02`` m and its mast
at ``0.51 - 0.25 = 0.26`` m, and the lift carriage's bottom is at ``0.34 + q_lift - 0.05 >= 0.19`` m for any lift
setpoint (``q_lift >= -0.1``). The floor-base cylinder pair would otherwise pass the bounding-sphere test (its
centre is 0.14 m above the floor, its bounding radius 0.25 m) and run a narrowphase test at every physics step.
``tests/test_contact_pairs.py`` checks that no contact recorded over real episodes and joint sweeps is lost.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hybrid_transport.paths import robot_mjcf_path
from hybrid_transport.sim.object_catalog import ObjectSpec, load_catalog
from hybrid_transport.sim.object_family import MAX_BOX_PIECES, MAX_CYLINDER_PIECES, FamilyInstance

ROBOT_PREFIXES = ("r0/", "r1/")
ARM_JOINTS = ("arm_lift_joint", "arm_flex_joint", "wrist_flex_joint")
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
FINGER_JOINTS = ("hand_l_finger_joint", "hand_r_finger_joint")
ROBOT_JOINTS = BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS
VELOCITY_ACTUATORS = ("base_x_vel", "base_y_vel", "base_yaw_vel", "arm_lift_vel", "arm_flex_vel", "wrist_flex_vel")
GRIPPER_ACTUATOR = "gripper_motor"
FINGERTIP_SITES = ("hand_l_fingertip_site", "hand_r_fingertip_site")
FINGERTIP_SENSORS = ("hand_l_fingertip_force", "hand_r_fingertip_force")
EE_POSE_SENSORS = ("ee_pos", "ee_quat")
EE_SITE = "ee_site"

#: Home configuration of one robot (joint order ROBOT_JOINTS): arm forward and raised,
#: hand pointing down, fingers open wide enough for every catalog object.
HOME_QPOS = np.array([0.0, 0.0, 0.0, 0.45, -1.3, -math.pi + 1.3, 0.06, 0.06])

OBJECT_ACTIVE_RGBA = np.array([0.85, 0.45, 0.15, 1.0])
_OBJECT_CONTACT_BIT = 1  # objects, table and floor collide with everything on bit 0
#: half the side of the square floor the robots drive on (m)
FLOOR_HALF_SIZE = 4.0
_HIDDEN_GROUP = 4
#: robot links whose geoms can never reach the floor (module doc), excluded from floor contacts
FLOOR_EXCLUDED_LINKS = ("base_link", "arm_lift_link")


@dataclass(frozen=True)
class SceneConfig:
    """Geometry and physics settings of the transport scene (randomization ranges live in the sampler)."""

    objects: tuple[str, ...] = ("bar", "cylinder", "board")
    robot_standoff: float = 0.78  # |x| of each robot's base origin from the table centre
    table_size: tuple[float, float] = (0.7, 0.5)  # table top extents in x and y
    table_height: float = 0.45  # default top height; episodes override it
    goal: tuple[float, float, float] = (0.0, 0.4, 0.8)
    timestep: float = 0.005
    impratio: float = 10.0
    object_condim: int = 4
    catalog_path: str | None = None
    #: add the procedural family's slot geoms (hybrid_transport.sim.object_family) to the object body
    family_slots: bool = False


#: the default scene (frozen, so one shared instance is safe)
DEFAULT_SCENE_CONFIG = SceneConfig()


@dataclass(frozen=True)
class EpisodeParams:
    """What one episode randomizes. ``instance`` is a procedural family's object (then ``object_name`` names its
    member, ``family/<member>``); None for a catalog object."""

    object_name: str
    mass: float
    friction: float
    table_height: float
    instance: FamilyInstance | None = None


@dataclass(frozen=True)
class RandomizationRanges:
    """Uniform ranges the episode sampler draws from (paper defaults)."""

    table_height: tuple[float, float] = (0.3, 0.6)
    mass: tuple[float, float] = (0.2, 1.0)
    friction: tuple[float, float] = (0.5, 1.0)

    def __post_init__(self) -> None:
        for name in ("table_height", "mass", "friction"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or lo <= 0:
                raise ValueError(f"randomization range '{name}' must satisfy 0 < low <= high, got {(lo, hi)}")


def sample_episode_params(
    rng: np.random.Generator, objects: tuple[str, ...], ranges: RandomizationRanges
) -> EpisodeParams:
    """Draw one episode: a shape uniformly from ``objects``, mass, friction and table height uniformly."""
    return EpisodeParams(
        object_name=objects[int(rng.integers(len(objects)))],
        mass=float(rng.uniform(*ranges.mass)),
        friction=float(rng.uniform(*ranges.friction)),
        table_height=float(rng.uniform(*ranges.table_height)),
    )


@dataclass(frozen=True)
class RobotHandles:
    """Indices of one robot's elements in the compiled scene."""

    prefix: str
    base_pos: np.ndarray  # placement of the robot's origin frame in the world
    base_yaw: float
    qpos_adr: np.ndarray  # (8,) in ROBOT_JOINTS order
    dof_adr: np.ndarray  # (8,)
    velocity_actuators: np.ndarray  # (6,) in VELOCITY_ACTUATORS order
    gripper_actuator: int
    ee_site: int
    fingertip_sites: np.ndarray  # (2,)
    force_sensor_adr: np.ndarray  # (2,) start of each 3-axis force sensor in sensordata
    ee_pose_sensor_adr: np.ndarray  # (2,) start of the ee world position (3) and quaternion (4) sensors

    def world_from_robot(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and translation mapping the robot's origin frame (Pinocchio's world) to the scene's world."""
        c, s = math.cos(self.base_yaw), math.sin(self.base_yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), self.base_pos.copy()


@dataclass(frozen=True)
class ShapeHandles:
    """The geoms of one catalog object inside the shared object body, and its unit-mass inertia."""

    spec: ObjectSpec
    geom_ids: np.ndarray
    unit_inertia: np.ndarray  # principal inertia of a 1 kg instance
    inertial_pos: np.ndarray
    inertial_quat: np.ndarray


@dataclass(frozen=True)
class FamilySlots:
    """The object body's resizable geoms that hold a procedural instance's pieces (boxes, then cylinders)."""

    boxes: np.ndarray
    cylinders: np.ndarray

    @property
    def all(self) -> np.ndarray:
        return np.concatenate([self.boxes, self.cylinders])


@dataclass
class Scene:
    """A compiled transport scene and the handles needed to randomize and read it."""

    config: SceneConfig
    model: mujoco.MjModel
    robots: tuple[RobotHandles, RobotHandles]
    shapes: dict[str, ShapeHandles]
    object_body: int
    object_qpos_adr: int
    object_dof_adr: int
    table_body: int
    table_geom: int
    goal_site: int
    table_half_height: float
    family: FamilySlots | None = None

    def object_spec(self, params: EpisodeParams) -> ObjectSpec:
        """The episode's object: its family instance's spec, or the catalog object's."""
        return params.instance.spec if params.instance is not None else self.shapes[params.object_name].spec

    def unit_mass_frame(self, params: EpisodeParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Principal inertia of 1 kg of the episode's object, its centre of mass and principal axes (object frame)."""
        if params.instance is not None:
            instance = params.instance
            return instance.unit_inertia, instance.inertial_pos, instance.inertial_quat
        shape = self.shapes[params.object_name]
        return shape.unit_inertia, shape.inertial_pos, shape.inertial_quat

    def make_model(self) -> mujoco.MjModel:
        """An independent copy of the compiled model, for one environment of a batch."""
        return copy_model(self.model)

    def apply_episode(self, model: mujoco.MjModel, data: mujoco.MjData, params: EpisodeParams) -> None:
        """Write ``params`` into ``model`` and reset ``data`` to the episode's initial state.

        The robots start at :data:`HOME_QPOS` (with their servo setpoints, the integrated-velocity
        actuators' activations, equal to it), the object rests at the table centre, at rest.
        """
        if params.instance is None and params.object_name not in self.shapes:
            raise ValueError(
                f"object '{params.object_name}' is not in this scene; available: {', '.join(self.shapes)}"
            )
        if params.instance is not None and self.family is None:
            raise ValueError(f"object '{params.object_name}' is a procedural instance: this scene has no family slots "
                             "(SceneConfig.family_slots)")
        if not (params.mass > 0 and params.friction > 0 and params.table_height > 0):
            raise ValueError(f"episode parameters must be positive, got {params}")
        for name, shape in self.shapes.items():
            _switch(model, shape.geom_ids, params.instance is None and name == params.object_name)
        if params.instance is not None:
            active = self._write_instance(model, params.instance)
        else:
            active = self.shapes[params.object_name].geom_ids
        model.geom_friction[active, 0] = params.friction
        unit_inertia, inertial_pos, inertial_quat = self.unit_mass_frame(params)
        body = self.object_body
        model.body_mass[body] = params.mass
        model.body_inertia[body] = params.mass * unit_inertia
        model.body_ipos[body] = inertial_pos
        model.body_iquat[body] = inertial_quat
        model.body_pos[self.table_body, 2] = params.table_height - self.table_half_height
        mujoco.mj_setConst(model, data)
        self.reset_state(model, data, params)

    def _write_instance(self, model: mujoco.MjModel, instance: FamilyInstance) -> np.ndarray:
        """Resize the family slots to ``instance``'s pieces, switch them on (the rest off); the active geoms.

        A slot's size, pose, bounding sphere (``geom_rbound``, MuJoCo's broad phase) and local bounding box
        (``geom_aabb``, centre and half sizes) are written together, as the compiler would have set them."""
        assert self.family is not None
        _switch(model, self.family.all, False)
        boxes = [piece for piece in instance.spec.pieces if piece.kind == "box"]
        cylinders = [piece for piece in instance.spec.pieces if piece.kind == "cylinder"]
        if len(boxes) > len(self.family.boxes) or len(cylinders) > len(self.family.cylinders):
            raise ValueError(f"instance of '{instance.member}' has {len(boxes)} boxes and {len(cylinders)} cylinders; "
                             f"the scene's slots hold {len(self.family.boxes)} and {len(self.family.cylinders)}")
        active = np.concatenate([self.family.boxes[: len(boxes)], self.family.cylinders[: len(cylinders)]])
        for geom, piece in zip(active, boxes + cylinders):
            size = piece.mujoco_size
            half = size if piece.kind == "box" else np.array([size[0], size[0], size[1]])
            model.geom_size[geom] = size
            model.geom_pos[geom] = piece.pos
            model.geom_quat[geom] = piece.quat
            model.geom_rbound[geom] = float(np.linalg.norm(half))
            model.geom_aabb[geom] = np.concatenate([np.zeros(3), half])
        _switch(model, active, True)
        return active

    def reset_state(self, model: mujoco.MjModel, data: mujoco.MjData, params: EpisodeParams) -> None:
        """Reset ``data`` to the initial state of an episode already written into ``model``."""
        mujoco.mj_resetData(model, data)
        for robot in self.robots:
            data.qpos[robot.qpos_adr] = HOME_QPOS
            # Integrated-velocity servos hold their activation as the position setpoint.
            data.act[model.actuator_actadr[robot.velocity_actuators]] = HOME_QPOS[:6]
        rest_height = params.table_height - self.object_spec(params).lowest_point() + 1e-4
        adr = self.object_qpos_adr
        data.qpos[adr : adr + 3] = (0.0, 0.0, rest_height)
        data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(model, data)

    def object_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (w, x, y, z) of the object frame."""
        return data.xpos[self.object_body].copy(), data.xquat[self.object_body].copy()

    def grasp_points_world(self, data: mujoco.MjData, object_name: str) -> np.ndarray:
        """The two grasp points of the active object in world coordinates, (2, 3)."""
        rot = data.xmat[self.object_body].reshape(3, 3)
        return data.xpos[self.object_body] + self.shapes[object_name].spec.grasp_points @ rot.T


def _switch(model: mujoco.MjModel, geoms: np.ndarray, active: bool) -> None:
    """Make object geoms collide and show (``active``) or neither."""
    model.geom_contype[geoms] = _OBJECT_CONTACT_BIT if active else 0
    model.geom_conaffinity[geoms] = _OBJECT_CONTACT_BIT if active else 0
    model.geom_rgba[geoms] = OBJECT_ACTIVE_RGBA if active else (0.0, 0.0, 0.0, 0.0)
    model.geom_group[geoms] = 0 if active else _HIDDEN_GROUP


def copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """Deep copy of an ``MjModel`` (its fields can then be changed independently)."""
    return copy.deepcopy(model)


def _add_object_geom(body: mujoco.MjsBody, name: str, condim: int) -> mujoco.MjsGeom:
    """One object geom, switched off (collision-free, hidden), with the object's contact settings."""
    geom = body.add_geom()
    geom.name = name
    geom.condim = condim
    geom.priority = 1
    geom.friction = (0.75, 0.005, 0.0001)
    geom.contype = 0
    geom.conaffinity = 0
    geom.rgba = (0.0, 0.0, 0.0, 0.0)
    geom.group = _HIDDEN_GROUP
    return geom


def _add_object_piece_geoms(spec: mujoco.MjSpec, body: mujoco.MjsBody, obj: ObjectSpec, condim: int) -> list[str]:
    names = []
    for k, piece in enumerate(obj.pieces):
        name = f"object/{obj.name}/{k}"
        geom = _add_object_geom(body, name, condim)
        geom.pos = piece.pos
        geom.quat = piece.quat
        if piece.kind == "box":
            geom.type = mujoco.mjtGeom.mjGEOM_BOX
            geom.size = piece.mujoco_size
        elif piece.kind == "cylinder":
            geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            geom.size = piece.mujoco_size
        else:
            mesh = spec.add_mesh()
            mesh.name = name
            mesh.uservert = piece.vertices.astype(np.float32).ravel()
            geom.type = mujoco.mjtGeom.mjGEOM_MESH
            geom.meshname = name
        names.append(name)
    return names


def _add_family_slots(body: mujoco.MjsBody, condim: int) -> list[str]:
    """The family's slot geoms (placeholder sizes; each instance writes its own at reset)."""
    names = []
    for kind, count in (("box", MAX_BOX_PIECES), ("cylinder", MAX_CYLINDER_PIECES)):
        for k in range(count):
            name = f"object/family/{kind}{k}"
            geom = _add_object_geom(body, name, condim)
            geom.type = mujoco.mjtGeom.mjGEOM_BOX if kind == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
            geom.size = (0.01, 0.01, 0.01)
            names.append(name)
    return names


def unit_mass_properties(obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Principal inertia, inertial position and orientation of a 1 kg, uniform-density instance."""
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body()
    body.name = "probe"
    body.add_freejoint()
    _add_object_piece_geoms(spec, body, obj, condim=3)
    model = spec.compile()
    mass = model.body_mass[1]
    return model.body_inertia[1] / mass, model.body_ipos[1].copy(), model.body_iquat[1].copy()


def _robot_lateral_offset() -> float:
    """y of the end-effector in the robot frame at the home pose (the arm's sideways offset)."""
    model = mujoco.MjModel.from_xml_path(str(robot_mjcf_path()))
    data = mujoco.MjData(model)
    data.qpos[:] = HOME_QPOS
    mujoco.mj_kinematics(model, data)
    return float(data.site(EE_SITE).xpos[1])


def _add_environment(spec: mujoco.MjSpec, config: SceneConfig, table_half_height: float) -> None:
    spec.option.timestep = config.timestep
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = config.impratio
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.visual.headlight.diffuse = (0.5, 0.5, 0.5)

    world = spec.worldbody
    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = (FLOOR_HALF_SIZE, FLOOR_HALF_SIZE, 0.05)
    floor.rgba = (0.55, 0.6, 0.65, 1.0)
    light = world.add_light()
    light.pos = (0.0, -1.0, 3.0)
    light.dir = (0.0, 0.3, -1.0)
    camera = world.add_camera()
    camera.name = "overview"
    camera.pos = (1.9, -2.1, 1.9)
    camera.quat = _look_at_quat(np.array([1.9, -2.1, 1.9]), np.array([0.0, 0.1, 0.5]))

    table = world.add_body()
    table.name = "table"
    table.pos = (0.0, 0.0, config.table_height - table_half_height)
    top = table.add_geom()
    top.name = "table_top"
    top.type = mujoco.mjtGeom.mjGEOM_BOX
    top.size = (config.table_size[0] / 2, config.table_size[1] / 2, table_half_height)
    top.rgba = (0.55, 0.38, 0.22, 1.0)
    top.friction = (0.5, 0.005, 0.0001)

    goal = world.add_site()
    goal.name = "goal"
    goal.pos = config.goal
    goal.size = (0.03, 0.03, 0.03)
    goal.rgba = (0.1, 0.8, 0.2, 0.5)


def _look_at_quat(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera quaternion: MuJoCo cameras look along their local -z with +y up."""
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.column_stack([right, up, -forward])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.ravel())
    return quat


def build_scene(config: SceneConfig = DEFAULT_SCENE_CONFIG, catalog: dict[str, ObjectSpec] | None = None) -> Scene:
    """Compose and compile the two-robot transport scene."""
    catalog = catalog if catalog is not None else load_catalog(config.catalog_path)
    missing = [name for name in config.objects if name not in catalog]
    if missing or not config.objects:
        raise ValueError(f"unknown object(s) {missing or '(none given)'}; the catalog has: {', '.join(catalog)}")
    if not 0.0 < config.timestep <= 0.01:
        raise ValueError(f"timestep must be in (0, 0.01] s, got {config.timestep}")

    table_half_height = 0.35  # taller than any sampled table, so the block always reaches the floor
    spec = mujoco.MjSpec()
    _add_environment(spec, config, table_half_height)

    lateral = _robot_lateral_offset()
    placements = []
    for k, prefix in enumerate(ROBOT_PREFIXES):
        side = -1.0 if k == 0 else 1.0
        yaw = 0.0 if k == 0 else math.pi
        # Robot k's end-effector sits `lateral` to its left; shift the base so it lines up with y = 0.
        pos = np.array([side * config.robot_standoff, side * lateral, 0.0])
        robot_spec = mujoco.MjSpec.from_file(str(robot_mjcf_path()))
        frame = spec.worldbody.add_frame()
        frame.pos = pos
        frame.quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        spec.attach(robot_spec, prefix=prefix, frame=frame)
        placements.append((pos, yaw))
        for link in FLOOR_EXCLUDED_LINKS:  # the floor is a geom of the world body
            exclude = spec.add_exclude()
            exclude.bodyname1, exclude.bodyname2 = "world", prefix + link

    object_body = spec.worldbody.add_body()
    object_body.name = "object"
    object_body.add_freejoint().name = "object_free"
    object_body.explicitinertial = True
    object_body.simple = False  # its inertial frame moves when the shape changes
    object_body.mass = 0.5
    object_body.inertia = (1e-3, 1e-3, 1e-3)
    geom_names = {name: _add_object_piece_geoms(spec, object_body, catalog[name], config.object_condim)
                  for name in config.objects}
    slot_names = _add_family_slots(object_body, config.object_condim) if config.family_slots else []

    model = spec.compile()

    shapes = {}
    for name in config.objects:
        inertia, ipos, iquat = unit_mass_properties(catalog[name])
        ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geom_names[name]])
        shapes[name] = ShapeHandles(catalog[name], ids, inertia, ipos, iquat)

    robots = tuple(_robot_handles(model, prefix, pos, yaw) for prefix, (pos, yaw) in zip(ROBOT_PREFIXES, placements))
    slot_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in slot_names], dtype=int)
    family = FamilySlots(slot_ids[:MAX_BOX_PIECES], slot_ids[MAX_BOX_PIECES:]) if config.family_slots else None
    object_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    free_joint = model.body_jntadr[object_id]
    scene = Scene(
        config=config,
        model=model,
        robots=robots,
        shapes=shapes,
        object_body=object_id,
        object_qpos_adr=int(model.jnt_qposadr[free_joint]),
        object_dof_adr=int(model.jnt_dofadr[free_joint]),
        table_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "table"),
        table_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table_top"),
        goal_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "goal"),
        table_half_height=table_half_height,
        family=family,
    )
    # Leave the template model in a valid episode state (first object, nominal values).
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams(config.objects[0], 0.5, 0.75, config.table_height))
    return scene


def _robot_handles(model: mujoco.MjModel, prefix: str, pos: np.ndarray, yaw: float) -> RobotHandles:
    def ident(kind: mujoco.mjtObj, name: str) -> int:
        index = mujoco.mj_name2id(model, kind, prefix + name)
        if index < 0:
            raise RuntimeError(f"robot element '{prefix + name}' missing from the compiled scene")
        return index

    joints = [ident(mujoco.mjtObj.mjOBJ_JOINT, j) for j in ROBOT_JOINTS]
    sensors = [ident(mujoco.mjtObj.mjOBJ_SENSOR, s) for s in FINGERTIP_SENSORS]
    pose_sensors = [ident(mujoco.mjtObj.mjOBJ_SENSOR, s) for s in EE_POSE_SENSORS]
    return RobotHandles(
        prefix=prefix,
        base_pos=pos,
        base_yaw=yaw,
        qpos_adr=model.jnt_qposadr[joints].copy(),
        dof_adr=model.jnt_dofadr[joints].copy(),
        velocity_actuators=np.array([ident(mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in VELOCITY_ACTUATORS]),
        gripper_actuator=ident(mujoco.mjtObj.mjOBJ_ACTUATOR, GRIPPER_ACTUATOR),
        ee_site=ident(mujoco.mjtObj.mjOBJ_SITE, EE_SITE),
        fingertip_sites=np.array([ident(mujoco.mjtObj.mjOBJ_SITE, s) for s in FINGERTIP_SITES]),
        force_sensor_adr=model.sensor_adr[sensors].copy(),
        ee_pose_sensor_adr=model.sensor_adr[pose_sensors].copy(),
    )
