"""The MJX backend of the grasp protocol: `jax.vmap` over grasps, `lax.scan` over time, jitted.

Same scene and protocol as the C backend (`c_backend`): the scene of `build_scene`, the control
table of `Protocol.schedule` (gripper ctrl, mocap target, tug and weight forces on the object's COM
set before every step), the same start state (`place`), the same verdict.

Objects are data, so there is one compile per gripper (not per gripper x object):
- per gripper, a template scene is compiled once: the gripper and an object body with K = `MAX_PIECES`
  mesh geoms (`template_model`);
- per object, the arrays that depend on it are swapped in (`object_fields`): each piece as a
  fixed-topology convex mesh (`convex.convex_template`: V vertices, 2V-4 faces, 3V-6 edges, padded
  by repetition) in the body (COM) frame; unused template pieces parked `_PARKED` m away, where they
  touch nothing; and the object body's mass, inertia, inertial frame and the constraint weights
  MuJoCo derives from them (`body_invweight0`, `dof_invweight0`), read from the object's own compiled
  C scene, so both backends run the same model numbers;
- a batch is B grasps of up to M objects (`MAX_OBJECTS_PER_CALL`) in S = B / G slots of G grasps
  of one object each (`default_group_size`): each slot gathers its object's fields by index and
  its G grasps share that one model (a vmap over grasps inside a vmap over slots). Gathering per
  grasp instead made vmap carry a model per grasp, every mesh and inertia field batched: 1.37x
  slower a step on the CPU; on an H100 the per-grasp-model rollout step cost ~3x a shared-model
  `mjx.step` (BUILD_NOTES.md; the grouped rollout is not measured there yet). An object's last
  slot is padded by repeating its first grasp. B, G and M are fixed per run, so shapes never change between calls.
  `compile_count()` counts traces (each trace is a compile).

Multi-device: the slot axis of a batch is sharded over all local devices with a 1-d
`jax.sharding.Mesh` (axis "grasp"); the object table is replicated. B is rounded up to a multiple of
G x the device count.

Precision: MJX runs in JAX's default float32 (the C backend in float64); the MJX-vs-C agreement is
measured in `experiments.bench_label --agreement` and BUILD_NOTES.md. Two float32 failures of MJX's
constraint step (the implicit integrator applying the solver's residual to light objects, and an
indefinite elliptic-cone Hessian) are corrected by `mjx_fixes`, installed when this module loads.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import threading
import time
import types
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_label._src import mjx_fixes
from mjx_label._src.convex import convex_template
from mjx_label._src.objects import MAX_PIECE_VERTICES, MAX_PIECES
from mjx_label._src.protocol import Protocol, relative_pose, verdict
from mjx_label._src.scene import Scene, build_scene, place

mjx_fixes.install()  # before anything here is traced: see mjx_fixes for the two float32 failures

MAX_OBJECTS_PER_CALL = 16  # M: objects one compiled batch can mix
# XLA's GPU default rounds float32 dots to TF32 (10-bit mantissa); on an H100 that made 46 of 3500
# rollouts diverge against 5 at full float32, at no cost in speed (BUILD_NOTES.md, fifth session)
MATMUL_PRECISION = "highest"
_PARKED = 100.0  # m: where unused template pieces sit (z of their geom position)
# fields of the object body that MuJoCo computes from its mass and inertia, copied per object
_BODY_FIELDS = (
    "body_mass",
    "body_subtreemass",
    "body_inertia",
    "body_ipos",
    "body_iquat",
    "body_invweight0",
    "dof_invweight0",
)

_compiles = 0
_compiles_lock = threading.Lock()


_compile_seconds = 0.0


def compile_count() -> int:
    """How many times the MJX rollout was traced (= compiled) in this process."""
    return _compiles


def compile_seconds() -> float:
    """Seconds spent compiling the MJX rollout in this process."""
    return _compile_seconds


def _on_accelerator() -> bool:
    return jax.default_backend() in ("gpu", "cuda", "rocm", "tpu")


def default_batch_size() -> int:
    """Grasps per MJX call: large on accelerators (to fill them), small on CPU."""
    return 8192 if _on_accelerator() else 64


def default_group_size(batch_size: int, devices: int = 1) -> int:
    """G, grasps per slot (one object, one shared model): 64 on accelerators, 8 on CPU, at most
    the batch's share of one of `devices` (so the batch is not rounded up past what was asked: 8
    grasps on 2 devices are 2 slots of 4, not 2 of 8). Larger G shares the model more widely;
    smaller G pads less (an object's last slot is padded up to G)."""
    return max(1, min(64 if _on_accelerator() else 8, int(batch_size) // max(1, int(devices))))


# ---- the per-gripper template -------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Template:
    """A gripper's MJX template: the compiled scene with K stand-in object pieces.

    Attributes:
      scene: the template `Scene` (MuJoCo C model of gripper + K stand-in pieces).
      model: its `mjx.Model` (numbers of the stand-ins; `object_fields` replaces them).
      object_geoms: (K,) geom ids of the template pieces; object_meshes: (K,) their mesh ids.
      layout: hashable static indices the rollout needs.
    """

    scene: Scene
    model: mjx.Model
    object_geoms: np.ndarray
    object_meshes: np.ndarray
    layout: tuple


def _stand_in_object(name: str, pieces: int):
    """`pieces` small disjoint cubes: an object with the template's piece count."""
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * 0.005
    faces = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]]
    )
    parts = tuple((cube + (0.0, 0.0, 0.02 * k), faces) for k in range(pieces))
    return types.SimpleNamespace(
        name=name, parts=parts, com=np.zeros(3), mass=0.1, inertia=np.eye(3) * 1e-5
    )


def template_model(
    gripper, protocol: Protocol, options=None, max_pieces: int = MAX_PIECES, max_contacts: int | None = None
) -> Template:
    """The MJX template of `gripper` for `protocol` (scene options from `protocol.scene_options`)
    with `max_pieces` object pieces (objects with more cannot use it).

    max_contacts: keep only this many contact points per step, the deepest (MJX's
    `max_contact_points`); None keeps every slot (4 per gripper-geom x piece pair, most of them far
    apart and inactive, but each a constraint row the solver carries)."""
    if not 1 <= max_pieces <= MAX_PIECES:
        raise ValueError(f"max_pieces must be in [1, {MAX_PIECES}], got {max_pieces}")
    scene = build_scene(gripper, _stand_in_object("template", max_pieces), protocol.scene_options(options))
    if max_contacts is not None:
        from mjx_label._src.scene import _index

        spec = scene.spec.copy()
        spec.add_numeric(name="max_contact_points", data=[float(max_contacts)])
        scene = _index(spec, spec.compile(), gripper, scene.obj, scene.options)
    m = scene.model
    geoms = np.asarray(scene.object_geoms)
    sides = tuple(scene.finger_geoms)
    side_of = np.full(m.ngeom, -1, dtype=np.int32)
    for j, s in enumerate(sides):
        side_of[scene.finger_geoms[s]] = j
    is_obj = np.zeros(m.ngeom, dtype=bool)
    is_obj[geoms] = True
    layout = (
        int(scene.hand_qpos),
        int(scene.object_qpos),
        int(scene.object_body),
        int(scene.mocap_id),
        len(sides),
        tuple(int(v) for v in side_of),
        tuple(bool(v) for v in is_obj),
        tuple(int(v) for v in m.geom_dataid[geoms]),
    )
    return Template(
        scene=scene,
        model=mjx.put_model(m),
        object_geoms=geoms,
        object_meshes=np.asarray(m.geom_dataid[geoms]),
        layout=layout,
    )


def object_fields(template: Template, scene: Scene) -> dict:
    """The arrays of `scene.obj` that replace the template's stand-ins (paths as `tree_replace` keys).

    `scene` is the object's C scene with the same gripper and options (body layouts must agree)."""
    tm, cm = template.scene.model, scene.model
    if (tm.nbody, tm.nv, tm.nq) != (cm.nbody, cm.nv, cm.nq):
        raise ValueError("the object's scene and the MJX template differ in bodies or joints")
    if scene.options != template.scene.options:
        raise ValueError(
            "the object's scene was built with other SceneOptions than the MJX template "
            "(build it with protocol.scene_options())"
        )
    obj = scene.obj
    com = np.asarray(obj.com, dtype=np.float64)
    fields = {name: np.asarray(getattr(cm, name), dtype=np.float32).copy() for name in _BODY_FIELDS}
    geom_pos = np.asarray(tm.geom_pos, dtype=np.float32).copy()
    geom_quat = np.asarray(tm.geom_quat, dtype=np.float32).copy()
    geom_rbound = np.asarray(tm.geom_rbound, dtype=np.float32).copy()
    # the template's own object mesh: a gripper's first meshes may be visual only (no convex data)
    mesh_type = type(template.model._impl.mesh_convex[int(template.object_meshes[0])])
    convex = []
    pieces = [
        np.asarray(p, dtype=np.float64)[np.asarray(vm, dtype=bool)]
        for p, vm, used in zip(obj.pieces, obj.vertex_mask, obj.piece_mask)
        if used
    ]
    if len(pieces) > len(template.object_geoms):
        raise ValueError(
            f"object {obj.name!r} has {len(pieces)} convex pieces, the MJX template only "
            f"{len(template.object_geoms)}: build the Labeller with max_pieces >= {len(pieces)}"
        )
    # the object's own pieces; parked template slots reuse piece 0's mesh (far away, it never touches)
    local = [piece - com for piece in pieces]
    meshes = [
        mesh_type(**{key: np.asarray(v, np.int32 if key == "edge" else np.float32)
                     for key, v in convex_template(points, MAX_PIECE_VERTICES).items()})
        for points in local
    ]
    for k, geom in enumerate(template.object_geoms):
        j = k if k < len(local) else 0
        convex.append(meshes[j])
        geom_quat[geom] = (1.0, 0.0, 0.0, 0.0)
        geom_pos[geom] = (0.0, 0.0, 0.0) if j == k else (0.0, 0.0, _PARKED + k)
        geom_rbound[geom] = np.linalg.norm(local[j], axis=1).max()
    fields.update(geom_pos=geom_pos, geom_quat=geom_quat, geom_rbound=geom_rbound)
    fields["object_convex"] = tuple(convex)
    return fields


def _stack(tables: Sequence[dict], size: int) -> dict:
    """Stack per-object field dicts along a new leading axis, padded to `size` by repeating the first."""
    tables = list(tables) + [tables[0]] * (size - len(tables))
    return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *tables)


# ---- the rollout ----------------------------------------------------------------------------------
def _quat_mat(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _com_in_hand(qpos, hq: int, oq: int):
    """(COM position (3,), rotation (3, 3)) of the object body in the hand frame."""
    rh = _quat_mat(qpos[hq + 3 : hq + 7] / jnp.linalg.norm(qpos[hq + 3 : hq + 7]))
    ro = _quat_mat(qpos[oq + 3 : oq + 7] / jnp.linalg.norm(qpos[oq + 3 : oq + 7]))
    return rh.T @ (qpos[oq : oq + 3] - qpos[hq : hq + 3]), rh.T @ ro


def _side_contacts(d, layout):
    """(S,) geom pairs in contact (penetrating) between each finger side and the object, from the
    contacts MJX found at the start of the last step (`d` after that step)."""
    _, _, _, _, n_sides, side_of, is_obj, _ = layout
    side_of = jnp.asarray(side_of)
    is_obj = jnp.asarray(is_obj)
    c = d._impl.contact
    g1, g2 = c.geom1, c.geom2
    side = jnp.where(is_obj[g1], side_of[g2], jnp.where(is_obj[g2], side_of[g1], -1))
    touching = (c.dist < 0) & (side >= 0)
    ngeom = side_of.shape[0]
    pair = g1 * ngeom + g2
    pair_side = jnp.zeros(ngeom * ngeom, jnp.int32).at[pair].max(jnp.where(touching, side + 1, 0))
    return jnp.stack([jnp.sum(pair_side == j + 1) for j in range(n_sides)])


@functools.partial(jax.jit, static_argnames=("layout", "ref_step", "limits"))
def _rollout(model, table, index, qpos, inputs, *, layout, ref_step, limits):
    """Run the protocol for a batch of S slots of G grasps: qpos (S, G, nq), index (S,) into
    `table` (M, ...) (the object of each slot, whose model its G grasps share), inputs the per-step
    (ctrl (T, nu), mocap_pos (T, 3), mocap_quat (T, 4), force per kg (T, 3)).

    The scan runs one step more than the protocol, on the last inputs: MJX finds contacts at the
    start of a step, so that step's contacts are those of the protocol's final state (the C backend
    collides the final state itself); its result is otherwise discarded.

    Returns (final qpos (S, G, nq), slip translation (S, G), slip rotation (S, G), steps held
    (S, G), contacts per side (S, G, n_sides))."""
    global _compiles
    with _compiles_lock:  # runs once per trace; every trace here is followed by a compile
        _compiles += 1
    hq, oq, obody, mocap, _, _, _, meshes = layout
    max_t, max_r = limits
    nstep = inputs[0].shape[0]

    def slot_model(idx):
        fields = dict(jax.tree_util.tree_map(lambda a: a[idx], table))
        convex = list(model._impl.mesh_convex)
        for mesh, piece in zip(meshes, fields.pop("object_convex")):
            convex[mesh] = piece
        fields["_impl.mesh_convex"] = tuple(convex)
        return model.tree_replace(fields)

    def one(m, q0):
        d = mjx.make_data(m).replace(qpos=q0)
        mass = m.body_mass[obody]

        def step(carry, inp):
            d, ref_c, ref_r, held, k, trans, rot, q_end = carry
            ctrl, mpos, mquat, force = inp
            xfrc = jnp.zeros_like(d.xfrc_applied).at[obody, :3].set(force * mass)
            d = d.replace(
                ctrl=jnp.broadcast_to(ctrl, d.ctrl.shape),
                mocap_pos=d.mocap_pos.at[mocap].set(mpos),
                mocap_quat=d.mocap_quat.at[mocap].set(mquat),
                xfrc_applied=xfrc,
            )
            d = mjx.step(m, d)
            live = k < nstep
            c, r = _com_in_hand(d.qpos, hq, oq)
            is_ref = k == ref_step
            ref_c = jnp.where(is_ref, c, ref_c)
            ref_r = jnp.where(is_ref, r, ref_r)
            step_trans = jnp.linalg.norm(c - ref_c)
            cos = (jnp.trace(ref_r.T @ r) - 1.0) / 2.0
            step_rot = jnp.arccos(jnp.clip(cos, -1.0, 1.0))
            out = live & (k >= ref_step) & ((step_trans > max_t) | (step_rot > max_r))
            held = jnp.where(out & (held == nstep), k - ref_step, held)
            trans = jnp.where(live, step_trans, trans)
            rot = jnp.where(live, step_rot, rot)
            q_end = jnp.where(live, d.qpos, q_end)
            return (d, ref_c, ref_r, held, k + 1, trans, rot, q_end), None

        dtype = d.qpos.dtype
        zero = jnp.zeros((), dtype)
        init = (d, jnp.zeros(3, dtype), jnp.eye(3, dtype=dtype), jnp.int32(nstep), jnp.int32(0), zero, zero, d.qpos)
        extended = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a[-1:]]), inputs)
        (d, _, _, held, _, trans, rot, q_end), _ = jax.lax.scan(step, init, extended)
        return q_end, trans, rot, held, _side_contacts(d, layout)

    def slot(idx, qs):
        m = slot_model(idx)
        return jax.vmap(lambda q0: one(m, q0))(qs)

    return jax.vmap(slot)(index, qpos)


def _control_inputs(scene: Scene, protocol: Protocol):
    """Per-step inputs (ctrl (T,), mocap_pos (T, 3), mocap_quat (T, 4), force per kg (T, 3))."""
    t = protocol.step_times()
    ctrl, pos, quat, _, _ = protocol.schedule(t)
    force = protocol.object_forces_world(t, 1.0)
    return tuple(np.asarray(a, np.float32) for a in (ctrl[:, None], pos, quat, force))


def start_qpos(scene: Scene, poses: np.ndarray) -> np.ndarray:
    """(n, nq) the start qpos of each grasp (T_obj_grasp (n, 4, 4)), as `place` sets it, vectorised."""
    from scipy.spatial.transform import Rotation

    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    data = mujoco.MjData(scene.model)
    place(scene, data, np.eye(4), forward=False)
    out = np.repeat(data.qpos[None], len(poses), axis=0)
    if not len(poses):
        return out
    rot = np.swapaxes(poses[:, :3, :3], 1, 2)  # the object in the world: inverse(grasp)
    pos = -np.einsum("nij,nj->ni", rot, poses[:, :3, 3])
    com = np.einsum("nij,j->ni", rot, np.asarray(scene.obj.com, dtype=np.float64)) + pos
    xyzw = Rotation.from_matrix(rot).as_quat(canonical=True)
    oq = scene.object_qpos
    out[:, oq : oq + 3] = com
    out[:, oq + 3 : oq + 7] = xyzw[:, [3, 0, 1, 2]]
    return out


# ---- batching over devices ----------------------------------------------------------------------
def _mesh():
    devices = np.asarray(jax.local_devices())
    return jax.sharding.Mesh(devices, ("grasp",))


def _sharded(array, mesh, spec):
    return jax.device_put(array, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(*spec)))


class Labeller:
    """Labels grasps of one gripper with MJX; caches the template and the compiled rollout.

    Build once per (gripper, protocol) and reuse for all objects: `label(scenes, poses, collides)`
    never recompiles for a new object (objects are data)."""

    def __init__(
        self,
        gripper,
        protocol: Protocol | None = None,
        batch_size: int | None = None,
        options=None,
        max_pieces: int = MAX_PIECES,
        group_size: int | None = None,
    ):
        self.gripper = gripper
        self.protocol = protocol or Protocol()
        self.template = template_model(gripper, self.protocol, options, max_pieces)
        ndev = jax.local_device_count()
        b = int(batch_size or default_batch_size())
        self.group_size = int(group_size or default_group_size(b, ndev))
        per_call = self.group_size * ndev
        self.batch_size = -(-b // per_call) * per_call
        self.slots = self.batch_size // self.group_size
        self.mesh = _mesh()
        self._model = self._replicated(self.template.model)
        self._inputs = None
        self._compiled = None
        self.compile_seconds = 0.0  # ahead-of-time compile of the rollout (once per Labeller)
        self.sim_seconds = 0.0

    @staticmethod
    def _lower(args, layout, p: Protocol):
        return _rollout.lower(
            *args,
            layout=layout,
            ref_step=p.close_steps - 1,
            limits=(float(p.max_slip_translation), float(p.max_slip_rotation)),
        ).compile()

    def _replicated(self, tree):
        return jax.tree_util.tree_map(lambda a: _sharded(a, self.mesh, ()), tree)

    def simulate(self, scenes: Sequence[Scene], poses: Sequence[np.ndarray]) -> list[dict]:
        """Run the protocol on `poses[i]` (n_i, 4, 4) of object `scenes[i]`; no collision filtering.

        Returns per object {"success", "contacts_per_side", "slip_translation", "slip_rotation",
        "time_held", "final_relative_pose"} with n_i rows (as `c_backend.simulate`)."""
        p = self.protocol
        if self._inputs is None:
            self._inputs = self._replicated(_control_inputs(self.template.scene, p))
        out = []
        for lo in range(0, len(scenes), MAX_OBJECTS_PER_CALL):
            out += self._simulate_group(scenes[lo : lo + MAX_OBJECTS_PER_CALL], poses[lo : lo + MAX_OBJECTS_PER_CALL])
        return out

    def _simulate_group(self, scenes, poses) -> list[dict]:
        p = self.protocol
        layout = self.template.layout
        m = self.template.scene.model
        table = self._replicated(_stack([object_fields(self.template, s) for s in scenes], MAX_OBJECTS_PER_CALL))
        qpos = [start_qpos(scene, ps) for scene, ps in zip(scenes, poses)]
        g, n_slots = self.group_size, self.slots
        # slots: (object, first row, rows) with rows <= G; an object's last slot is padded
        slots = [(i, lo, min(g, len(q) - lo)) for i, q in enumerate(qpos) for lo in range(0, len(q), g)]
        results = {k: [] for k in ("qpos", "trans", "rot", "held", "contacts")}
        start = time.perf_counter()
        for first in range(0, len(slots), n_slots):
            chunk = slots[first : first + n_slots]
            q = np.zeros((n_slots, g, m.nq), np.float32)
            idx = np.zeros(n_slots, np.int32)
            for k, (i, lo, rows) in enumerate(chunk):
                q[k, :rows] = qpos[i][lo : lo + rows]
                q[k, rows:] = qpos[i][lo]
                idx[k] = i
            q[len(chunk) :] = q[0]  # spare slots rerun the first one
            idx[len(chunk) :] = idx[0]
            args = (self._model, table, _sharded(idx, self.mesh, ("grasp",)), _sharded(q, self.mesh, ("grasp",)), self._inputs)
            if self._compiled is None:
                t0 = time.perf_counter()
                with jax.default_matmul_precision(MATMUL_PRECISION):
                    self._compiled = self._lower(args, layout, p)
                self.compile_seconds = time.perf_counter() - t0
                start += self.compile_seconds
                global _compile_seconds
                _compile_seconds += self.compile_seconds
            res = jax.device_get(self._compiled(*args))
            for key, value in zip(results, res):
                value = np.asarray(value)
                results[key] += [value[k, :rows] for k, (_, _, rows) in enumerate(chunk)]
        self.sim_seconds += time.perf_counter() - start
        empty = {"qpos": np.zeros((0, m.nq)), "trans": np.zeros(0), "rot": np.zeros(0), "held": np.zeros(0),
                 "contacts": np.zeros((0, layout[4]))}
        out = []
        for i, scene in enumerate(scenes):
            mine = [k for k, slot in enumerate(slots) if slot[0] == i]  # in row order
            cat = {key: np.concatenate([v[k] for k in mine]) for key, v in results.items()} if mine else empty
            out.append(_outcomes(p, self.template, cat["qpos"], cat["trans"], cat["rot"], cat["held"], cat["contacts"], scene))
        return out


def _outcomes(p: Protocol, template: Template, qpos, trans, rot, held, contacts, scene) -> dict:
    hq, oq = template.layout[0], template.layout[1]
    qpos = np.asarray(qpos, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    rot = np.asarray(rot, dtype=np.float64)
    disturb = p.duration - p.close_time
    finite = np.isfinite(trans) & np.isfinite(rot) & np.isfinite(qpos).all(axis=1)
    contacts = np.asarray(contacts, dtype=np.int64)
    trans, rot = np.where(finite, trans, np.nan), np.where(finite, rot, np.nan)
    return {
        "success": verdict(p, trans, rot, contacts),
        "contacts_per_side": contacts,
        "slip_translation": trans,
        "slip_rotation": rot,
        "time_held": np.minimum(np.asarray(held) * p.timestep, disturb),
        "final_relative_pose": relative_pose(qpos[:, hq : hq + 7], qpos[:, oq : oq + 7], scene.obj.com),
    }


_labellers: dict = {}


def labeller(gripper, protocol: Protocol, batch_size: int | None = None, max_pieces: int | None = None) -> Labeller:
    """The cached `Labeller` of (gripper, protocol, batch size, template pieces) in this process."""
    batch_size = int(batch_size or default_batch_size())
    max_pieces = int(max_pieces or MAX_PIECES)
    digest = hashlib.sha256(gripper.xml.encode()).hexdigest()
    key = (gripper.name, digest, protocol, batch_size, max_pieces, jax.local_device_count())
    if key not in _labellers:
        _labellers[key] = Labeller(gripper, protocol, batch_size, max_pieces=max_pieces)
    return _labellers[key]
