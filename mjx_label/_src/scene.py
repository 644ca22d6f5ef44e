"""The labelling scene shared by both backends (MJX and MuJoCo C): a gripper and a free object.

Layout (world frame = the gripper base frame at the start, DESIGN.md: +Z approach, +X closing):
- `mocap`: a mocap body at the origin, the kinematic target of the hand (the protocol moves it to
  shake); it has no geoms.
- `hand`: a dynamic body with a free joint at the origin; the gripper's own spec is attached inside
  it with the prefix `SceneOptions.prefix` (its root body becomes `gripper/base`, fixed to `hand`).
  An equality weld (stiff solref) ties `hand` to `mocap`, so moving the mocap drags the hand through
  the constraint instead of teleporting it (a teleported hand pumps energy into the contacts,
  REFERENCE.md).
- `object`: a free body whose frame is the object's centre of mass (`obj.com`); its convex parts are
  mesh geoms offset by `-obj.com` (contype=1, conaffinity=2, so they touch the gripper, whose geoms
  have contype=2, conaffinity=1, and never each other); mass and full inertia from the object at the
  body frame (explicit inertial), raised to `SceneOptions.min_object_mass` for a lighter object
  (`simulated_mass`). A grasp `T_obj_grasp` puts the object frame at `inverse(grasp)`
  in the world (`place`).
- no floor; gravity 0 (the protocol sets gravity itself when it needs it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import mujoco
import numpy as np

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_SOLVERS = {
    "newton": mujoco.mjtSolver.mjSOL_NEWTON,
    "cg": mujoco.mjtSolver.mjSOL_CG,
    "pgs": mujoco.mjtSolver.mjSOL_PGS,
}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


@dataclasses.dataclass(frozen=True)
class SceneOptions:
    """Simulation and contact settings of the labelling scene.

    Attributes:
      timestep: s; 0.004 s = 250 Hz, GraspDataGen's rate.
      integrator: "implicitfast" (stable with the stiff weld and finger damping; what MJX supports).
      solver: "newton" (converges in few iterations; MJX supports it).
      iterations, ls_iterations: solver and line-search iteration caps.
      cone: friction cone, "elliptic" (the true Coulomb cone; with pyramidal cones, objects held by
        a 1 g tug crept out of the fingers in MJX while the C engine held them, BUILD_NOTES.md).
      impratio: ratio of frictional to normal constraint impedance; 10 makes friction stiff relative
        to the normal force, so a held object does not creep (MuJoCo's advice for grasping with
        elliptic cones); MJX and C then agree to ~0.2 mm over a tug.
      gravity: (3,) m/s^2, world frame; zero while closing (GraspDataGen's protocol), the protocol
        changes `model.opt.gravity` itself if it wants gravity later.
      object_friction: (sliding, torsional, rolling) of the object geoms; ACRONYM's sliding 1.0.
      object_condim: 4 (sliding + torsional: with condim 3 objects pivot about the closing axis).
        Torsional 0.02 m (a contact patch of ~2 cm): the C engine's 1-2 contact points per pad
        otherwise let objects pivot about the closing axis where MJX's 4-point manifolds resist,
        and grasps near the rotation bound got different labels from the two backends.
      object_solref: (timeconst, dampratio) of the object geoms; 0.008 s (MuJoCo's default 0.02
        let 40 N fingers sink > 1 mm into objects and squeeze some out violently). MuJoCo mixes it
        with the pads' 0.004 s and then clamps to 2 timesteps: 0.008 s at 250 Hz.
      object_solimp: impedance of the object geoms, the pads' (0.95, 0.99): with MuJoCo's default
        (0.9, 0.95) the clamped contacts stayed soft enough for the C engine to squeeze held
        objects out at the start of the shake where MJX kept them (a 400 Hz timestep, which lifts
        the clamp, fixed that too at 1.6x the steps).
      min_object_mass: kg; a lighter object is simulated at this mass (its density raised, so the
        inertia scales with it and the shape's mass distribution is kept). At ACRONYM's 150 kg/m^3
        the small procedural objects weigh 3-25 g with inertias down to 3e-7 kg m^2: against
        ~20 N of pad force, both engines' contact dynamics there are numerical (MuJoCo C
        squeezed such objects out of grasps MJX held, and float32 MJX diverged on them:
        BUILD_NOTES.md, gx-5); grasp evaluations in MuJoCo commonly fix the mass (0.2 kg in
        NVIDIA's settings, REFERENCE.md). Heavier objects keep their own mass, so a grasp still
        fails on an object too heavy for its grip.
      weld_solref: (timeconst, dampratio) of the hand-to-mocap weld; 0.008 s = 2 timesteps, the
        stiffest MuJoCo accepts at 250 Hz without clamping.
      weld_solimp: impedance of the weld, close to 1 so it holds under contact loads.
      prefix: name prefix of the attached gripper's elements.
    """

    timestep: float = 0.004
    integrator: str = "implicitfast"
    solver: str = "newton"
    iterations: int = 50
    ls_iterations: int = 20
    cone: str = "elliptic"
    impratio: float = 10.0
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    object_friction: tuple[float, float, float] = (1.0, 0.02, 0.0001)
    object_condim: int = 4
    object_solref: tuple[float, float] = (0.008, 1.0)
    object_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    min_object_mass: float = 0.05
    weld_solref: tuple[float, float] = (0.008, 1.0)
    weld_solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)
    prefix: str = "gripper/"


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A compiled labelling scene and the indices the backends need.

    Attributes:
      spec: the `MjSpec` it was compiled from (edit a copy, not this one, once compiled).
      model: the compiled `MjModel`.
      gripper, obj, options: what it was built from.
      mocap_body: body id of the mocap target; mocap_id: its index in `data.mocap_pos`.
      hand_body: body id of the dynamic hand (free joint, welded to the mocap).
      hand_qpos, hand_dof: qpos (7) and dof (6) addresses of the hand's free joint.
      base_body: body id of the gripper's base (`gripper/base`), fixed in `hand`.
      weld_id: equality id of the hand-to-mocap weld.
      object_body: body id of the object (frame at the object's COM).
      object_qpos, object_dof: qpos (7) and dof (6) addresses of the object's free joint.
      gripper_qpos: qpos addresses of `gripper.joints` (the closing trajectory), (J,).
      object_geoms: geom ids of the object's convex pieces.
      gripper_geoms: geom ids of every gripper collision geom (palm included).
      finger_geoms: {side: geom ids} of the finger collision geoms, side -1 / +1 as `pad_sides`: a
        geom on a pad's kinematic chain takes that pad's side, any other (a parallelogram's outer
        link) the side of the closing axis it sits on in the open hand.
      pad_geoms: geom ids of `gripper.pad_geoms`, in that order.
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    gripper: object
    obj: object
    options: SceneOptions
    mocap_body: int
    mocap_id: int
    hand_body: int
    hand_qpos: int
    hand_dof: int
    base_body: int
    weld_id: int
    object_body: int
    object_qpos: int
    object_dof: int
    gripper_qpos: np.ndarray
    object_geoms: np.ndarray
    gripper_geoms: np.ndarray
    finger_geoms: Mapping[int, np.ndarray]
    pad_geoms: np.ndarray

    def make_data(self) -> mujoco.MjData:
        """A fresh `MjData` for the model."""
        return mujoco.MjData(self.model)


def simulated_mass(obj, options: SceneOptions | None = None) -> tuple[float, np.ndarray]:
    """(mass kg, inertia about the COM (3, 3) kg m^2) that the scene gives `obj`: its own, or both
    scaled up to `options.min_object_mass` for a lighter object."""
    opt = options or SceneOptions()
    scale = max(1.0, float(opt.min_object_mass) / float(obj.mass))
    return float(obj.mass) * scale, np.asarray(obj.inertia, dtype=np.float64) * scale


def build_scene(gripper, obj, options: SceneOptions | None = None) -> Scene:
    """The scene of `gripper` (a `procgrip.Gripper`) and `obj` (an `mjx_label.Object`)."""
    opt = options or SceneOptions()
    spec = mujoco.MjSpec()
    spec.modelname = f"scene_{gripper.name}_{obj.name}"
    # an imported gripper's meshes are files next to its MJCF: the scene compiles them from memory
    spec.assets = dict(gripper.assets)
    spec.option.timestep = opt.timestep
    spec.option.integrator = _INTEGRATORS[opt.integrator]
    spec.option.solver = _SOLVERS[opt.solver]
    spec.option.iterations = opt.iterations
    spec.option.ls_iterations = opt.ls_iterations
    spec.option.cone = _CONES[opt.cone]
    spec.option.impratio = opt.impratio
    spec.option.gravity = list(opt.gravity)

    mocap = spec.worldbody.add_body(name="mocap", mocap=True)
    hand = spec.worldbody.add_body(name="hand")
    hand.add_freejoint(name="hand_free")
    frame = hand.add_frame()
    frame.attach_body(gripper.spec().body("base"), opt.prefix, "")
    spec.add_equality(
        name="hand_weld",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=mocap.name,
        name2=hand.name,
        data=([0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1] + [0.0] * mujoco.mjNEQDATA)[: mujoco.mjNEQDATA],
        solref=list(opt.weld_solref),
        solimp=list(opt.weld_solimp),
    )

    com = np.asarray(obj.com, dtype=np.float64)
    body = spec.worldbody.add_body(name="object", pos=com.tolist())
    body.add_freejoint(name="object_free")
    mass, inertia = simulated_mass(obj, opt)
    body.explicitinertial = True
    body.mass = mass
    body.ipos = [0.0, 0.0, 0.0]
    body.fullinertia = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    for k, (verts, faces) in enumerate(obj.parts):
        mesh = spec.add_mesh(name=f"object_part{k}")
        mesh.uservert = (np.asarray(verts, dtype=np.float64) - com).ravel().tolist()
        mesh.userface = np.asarray(faces, dtype=np.int32).ravel().tolist()
        body.add_geom(
            name=f"object_part{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh.name,
            contype=1,
            conaffinity=2,
            condim=opt.object_condim,
            friction=list(opt.object_friction),
            solref=list(opt.object_solref),
            solimp=list(opt.object_solimp),
            rgba=[0.8, 0.5, 0.3, 1.0],
        )

    model = spec.compile()
    return _index(spec, model, gripper, obj, opt)


def _index(spec, model, gripper, obj, opt: SceneOptions) -> Scene:
    p = opt.prefix
    mocap_body = model.body("mocap").id
    hand_body = model.body("hand").id
    hand_joint = model.joint("hand_free").id
    object_body = model.body("object").id
    object_joint = model.joint("object_free").id
    base_body = model.body(p + "base").id

    def in_hand(b: int) -> bool:
        while b != 0:
            if b == hand_body:
                return True
            b = int(model.body_parentid[b])
        return False

    object_geoms = np.flatnonzero(model.geom_bodyid == object_body)
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    gripper_geoms = np.array(
        [g for g in range(model.ngeom) if collides[g] and in_hand(int(model.geom_bodyid[g]))]
    )
    pad_geoms = np.array([model.geom(p + g).id for g in gripper.pad_geoms])

    def chain(b: int) -> set[int]:
        out = set()
        while b != 0:
            out.add(b)
            b = int(model.body_parentid[b])
        return out

    pad_chains = [(chain(int(model.geom_bodyid[g])), side) for g, side in zip(pad_geoms, gripper.pad_sides)]
    # links outside every pad's chain (the outer links of a parallelogram finger) belong to the side
    # they sit on along the closing axis (+X) in the open hand
    data = mujoco.MjData(model)
    data.qpos[[model.jnt_qposadr[model.joint(p + j).id] for j in gripper.joints]] = gripper.q(0.0)
    mujoco.mj_kinematics(model, data)
    base_pos, base_rot = data.xpos[base_body], data.xmat[base_body].reshape(3, 3)
    sides: dict[int, list[int]] = {}
    for name in gripper.finger_geoms:
        gid = model.geom(p + name).id
        b = int(model.geom_bodyid[gid])
        side = next((s for ch, s in pad_chains if b in ch), None)
        if side is None:
            x = (base_rot.T @ (data.geom_xpos[gid] - base_pos))[0]
            side = -1 if x < 0 else 1
        sides.setdefault(int(side), []).append(gid)

    return Scene(
        spec=spec,
        model=model,
        gripper=gripper,
        obj=obj,
        options=opt,
        mocap_body=mocap_body,
        mocap_id=int(model.body_mocapid[mocap_body]),
        hand_body=hand_body,
        hand_qpos=int(model.jnt_qposadr[hand_joint]),
        hand_dof=int(model.jnt_dofadr[hand_joint]),
        base_body=base_body,
        weld_id=model.equality("hand_weld").id,
        object_body=object_body,
        object_qpos=int(model.jnt_qposadr[object_joint]),
        object_dof=int(model.jnt_dofadr[object_joint]),
        gripper_qpos=np.array(
            [model.jnt_qposadr[model.joint(p + j).id] for j in gripper.joints], dtype=np.int64
        ),
        object_geoms=object_geoms,
        gripper_geoms=gripper_geoms,
        finger_geoms={s: np.array(v) for s, v in sorted(sides.items())},
        pad_geoms=pad_geoms,
    )


def object_world_pose(grasp: np.ndarray) -> np.ndarray:
    """World pose (4x4) of the object frame when the gripper base sits at the origin: inverse(grasp)."""
    grasp = np.asarray(grasp, dtype=np.float64)
    rot, pos = grasp[:3, :3], grasp[:3, 3]
    out = np.eye(4)
    out[:3, :3] = rot.T
    out[:3, 3] = -rot.T @ pos
    return out


def object_qpos(scene: Scene, grasp: np.ndarray) -> np.ndarray:
    """The object's free-joint qpos (7: COM position, wxyz) that realises `grasp` (T_obj_grasp)."""
    pose = object_world_pose(grasp)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3]).ravel())
    pos = pose[:3, :3] @ np.asarray(scene.obj.com, dtype=np.float64) + pose[:3, 3]
    return np.concatenate([pos, quat])


def place(scene: Scene, data: mujoco.MjData, grasp: np.ndarray, forward: bool = True) -> None:
    """Reset `data` to the start of a grasp: gripper base at the world origin (identity), mocap at the
    origin, gripper joints open (q(0)), controls 0 (open), object at `inverse(grasp)` with its COM
    offset, all velocities zero. Runs `mj_forward` unless `forward` is False."""
    m = scene.model
    mujoco.mj_resetData(m, data)
    data.mocap_pos[scene.mocap_id] = 0.0
    data.mocap_quat[scene.mocap_id] = (1.0, 0.0, 0.0, 0.0)
    data.qpos[scene.hand_qpos : scene.hand_qpos + 7] = (0, 0, 0, 1, 0, 0, 0)
    data.qpos[scene.gripper_qpos] = scene.gripper.q(0.0)
    data.qpos[scene.object_qpos : scene.object_qpos + 7] = object_qpos(scene, grasp)
    data.qvel[:] = 0.0
    if m.nu:
        data.ctrl[:] = 0.0
    if forward:
        mujoco.mj_forward(m, data)
