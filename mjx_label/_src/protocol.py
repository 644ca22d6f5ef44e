"""The close-and-disturb grasp protocol shared by the labelling backends, and its outcomes.

A `Protocol` is a frozen description of what happens to one grasp, from the open hand at the
origin (`place`) to the verdict. The targets it prescribes are pure functions of time
(`Protocol.schedule`), in the frame of the gripper at the start (= the world frame of the scene,
since `place` puts the hand at the identity), so every backend (MuJoCo C now, MJX later) drives the
same sequence:

1. Close, gravity off (GraspDataGen): ctrl = s ramps linearly 0 -> 1 over `close_ramp` s, then holds
   at 1 until `close_time`. The procgrip actuators are force-limited PD drives and the finger joints
   are damped, so a slow ramp closes gently (REFERENCE.md: fast closing launches light objects).
2. Tugs, gravity off (GraspDataGen's released sequence): `len(tug_directions)` constant forces of
   `tug_g` x g x object mass, each `tug_duration` s, on the object's COM (`xfrc_applied`), along the
   normalised directions (0,0,1), (0,2,1), (0,-2,1), (2,0,1), (-2,0,1) of the gripper frame (rotated
   by the commanded hand pose, which is the identity during the tugs).
3. Shake, gravity on (ACRONYM style): the mocap target rotates about the gripper's y axis (through
   the base origin) by `shake_angle` sin(2 pi f t) and translates along the approach axis by
   `shake_translation` sin(2 pi f t), f = `shake_frequency`, for `shake_duration` s. Both are
   multiplied by a smooth fade-in/out envelope of a quarter period (`_envelope`), so the target
   starts and ends at rest with zero velocity. The hand is never moved directly: it is dragged by
   the weld to the mocap (REFERENCE.md: a teleported hand pumps energy into the contacts).

Gravity during the shake: a force `object mass x gravity` along `gravity_direction` in the world
(start-gripper) frame, applied on the object only (through `xfrc_applied`, like the tugs; the hand is
held by the weld and the fingers by their drives, so gravity on them would only test those, not the
grasp). The default direction is +Z, the gripper's approach axis at the start: the pose of a
top-down pick, where gravity pulls the object out of the fingers. World -Z of the scene would press
the object into the palm and test nothing. GraspDataGen runs its tugs gravity-off and so do we; the
shake adds the weight on top of the inertial loads, the realistic and stricter case. Putting gravity
on the object as an applied force (instead of switching `model.opt.gravity`) keeps one model and
lets `mujoco.rollout` and a `lax.scan` express the whole schedule as per-step inputs.

Verdict (`evaluate`): with `T_ho(t)` the object frame in the hand frame, `T_ho(close)` its value at
the end of closing, the slip at t is the COM translation and the rotation angle of
`T_ho(close)^-1 T_ho(t)`. A grasp succeeds when, at the end, slip translation <= `max_slip_translation`
and slip rotation <= `max_slip_rotation`, and every finger side (`scene.finger_geoms` keys) has at
least one contact between one of its geoms and an object geom. Open-gripper collisions at the start
are failures without simulation.

Versioning: `PROTOCOL_VERSION` names the labels a protocol produces. Any change to a default that
can change a label (a duration, amplitude, force, threshold, timestep, the scene's solver or
contact settings in `SceneOptions`, or the success rule) bumps the number ("gx-1" -> "gx-2", the
switch from pyramidal to elliptic cones; "gx-2" -> "gx-4", stiffer and torsionally stickier object contacts;
"gx-4" -> "gx-5", objects simulated at 50 g or more);
changes that cannot change a label (speed, refactors) keep it. A `Protocol` whose fields differ from
the defaults reports `version` = PROTOCOL_VERSION + "+custom-<hash of its fields>", so shards labelled
with a non-default protocol never pass for default ones.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time

import numpy as np

from mjx_label._src.scene import SceneOptions
from mjx_label._src.shards import diverged, gripper_digest

# gx-1 -> gx-2: elliptic cones, impratio 10, object solref 0.008 s. gx-3 (400 Hz, torsional 0.02 m)
# lived one commit; gx-4: object torsional friction 0.02 m and object solimp (0.95, 0.99) at 250 Hz
# (BUILD_NOTES.md, MJX vs C agreement); gx-5: objects lighter than 50 g simulated at 50 g
# (`SceneOptions.min_object_mass`).
PROTOCOL_VERSION = "gx-5"

GRAVITY = 9.81  # m/s^2

TUG_DIRECTIONS = ((0.0, 0.0, 1.0), (0.0, 2.0, 1.0), (0.0, -2.0, 1.0), (2.0, 0.0, 1.0), (-2.0, 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class Protocol:
    """The grasp protocol (module docstring). Times in s, lengths in m, angles in rad.

    Attributes:
      timestep: simulation step, s (250 Hz, GraspDataGen's rate); must equal the scene's, and
        the phase durations must be whole numbers of it.
      close_ramp: ctrl ramps 0 -> 1 over this long (0.5 s: fingers at most ~0.1-0.2 m/s).
      close_time: end of the closing phase (ramp + hold), s.
      tug_g: tug force in object weights (GraspDataGen: 1 g x mass).
      tug_duration: seconds per tug.
      tug_directions: tug directions in the gripper frame (normalised when used).
      shake_duration: seconds of shaking.
      shake_angle: rotation amplitude about the gripper's y axis, rad.
      shake_translation: translation amplitude along the approach axis (+Z), m.
      shake_frequency: Hz (both motions, in phase).
      gravity: m/s^2 on the object during the shake.
      gravity_direction: direction of gravity in the world (start-gripper) frame during the shake;
        +Z = the approach axis = a top-down pick.
      max_slip_translation: m, allowed COM displacement relative to the hand (end vs end of closing).
      max_slip_rotation: rad, allowed rotation relative to the hand.
    """

    timestep: float = 0.004
    close_ramp: float = 0.5
    close_time: float = 1.0
    tug_g: float = 1.0
    tug_duration: float = 0.5
    tug_directions: tuple[tuple[float, float, float], ...] = TUG_DIRECTIONS
    shake_duration: float = 1.0
    shake_angle: float = 0.25
    shake_translation: float = 0.02
    shake_frequency: float = 2.0
    gravity: float = GRAVITY
    gravity_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    max_slip_translation: float = 0.02
    max_slip_rotation: float = 0.35

    def __post_init__(self):
        if not self.timestep > 0:
            raise ValueError(f"Protocol.timestep must be > 0 s, got {self.timestep}")
        # a phase boundary between two steps would put the slip reference (the last closing step)
        # and the first tug step in different places on the two backends' clocks
        for name in ("close_time", "tug_duration", "shake_duration"):
            value = getattr(self, name)
            steps = value / self.timestep
            if value <= 0 or abs(steps - round(steps)) > 1e-6:
                raise ValueError(
                    f"Protocol.{name} = {value} s is not a positive whole number of timesteps "
                    f"({self.timestep} s: {steps:.3f} steps)"
                )

    # ---- identity -------------------------------------------------------------------------------
    @property
    def version(self) -> str:
        """`PROTOCOL_VERSION` for the defaults, else PROTOCOL_VERSION + "+custom-<hash>"."""
        if self == Protocol():
            return PROTOCOL_VERSION
        text = json.dumps(dataclasses.asdict(self), sort_keys=True)
        return f"{PROTOCOL_VERSION}+custom-{hashlib.sha256(text.encode()).hexdigest()[:10]}"

    def scene_options(self, base: SceneOptions | None = None) -> SceneOptions:
        """`base` (default `SceneOptions()`) with this protocol's timestep and zero model gravity."""
        base = base or SceneOptions()
        return dataclasses.replace(base, timestep=self.timestep, gravity=(0.0, 0.0, 0.0))

    # ---- phases -------------------------------------------------------------------------------
    @property
    def tug_time(self) -> float:
        """End of the tug phase, s."""
        return self.close_time + len(self.tug_directions) * self.tug_duration

    @property
    def duration(self) -> float:
        """End of the protocol, s."""
        return self.tug_time + self.shake_duration

    def _steps(self, seconds: float) -> int:
        return int(round(seconds / self.timestep))

    @property
    def close_steps(self) -> int:
        """Steps of the closing phase; the state after step `close_steps - 1` is the slip reference."""
        return self._steps(self.close_time)

    @property
    def nstep(self) -> int:
        """Steps of the whole protocol."""
        return self._steps(self.duration)

    def step_times(self) -> np.ndarray:
        """(nstep,) the time at the start of each step (the targets of step k are schedule(k dt))."""
        return np.arange(self.nstep) * self.timestep

    # ---- the schedule (pure functions of time) -----------------------------------------------
    def _envelope(self, u: np.ndarray) -> np.ndarray:
        """Fade in/out over a quarter period at both ends of the shake, smoothstep; u = shake time."""
        fade = min(0.25 / self.shake_frequency, 0.5 * self.shake_duration)
        w = np.clip(np.minimum(u, self.shake_duration - u) / fade, 0.0, 1.0)
        return w * w * (3.0 - 2.0 * w)

    def schedule(self, t):
        """The targets at time(s) t (scalar or (T,)), in the start-gripper (= world) frame.

        Returns (ctrl_s, mocap_pos, mocap_quat, object_force, gravity_on):
          ctrl_s (T,): the gripper control s in [0, 1];
          mocap_pos (T, 3), mocap_quat (T, 4, wxyz): the hand target, the offset from the start pose;
          object_force (T, 3): the tug force on the object's COM in units of object weight
            (mass x `gravity`), gripper frame (rotate by mocap_quat for the world);
          gravity_on (T,) bool: the object's weight acts, along `gravity_direction` (world).
        Scalar t gives the same with the leading axis dropped.
        """
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = len(t)
        ctrl = np.clip(t / self.close_ramp, 0.0, 1.0) if self.close_ramp > 0 else np.ones(n)

        # phase boundaries: t = k dt lands a rounding error either side of them; decide with a
        # small bias so step k = round(boundary / dt) always starts the next phase
        tb = t + 1e-9
        force = np.zeros((n, 3))
        dirs = np.asarray(self.tug_directions, dtype=np.float64).reshape(-1, 3)
        dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        k = np.floor((tb - self.close_time) / self.tug_duration).astype(np.int64)
        tugging = (tb >= self.close_time) & (tb < self.tug_time) & (k >= 0) & (k < len(dirs))
        force[tugging] = self.tug_g * dirs[k[tugging]]

        u = t - self.tug_time
        shaking = (tb - self.tug_time >= 0.0) & (tb - self.tug_time < self.shake_duration)
        wave = np.where(shaking, np.sin(2.0 * np.pi * self.shake_frequency * u) * self._envelope(u), 0.0)
        angle = self.shake_angle * wave
        pos = np.zeros((n, 3))
        pos[:, 2] = self.shake_translation * wave
        quat = np.zeros((n, 4))
        quat[:, 0] = np.cos(0.5 * angle)
        quat[:, 2] = np.sin(0.5 * angle)
        gravity_on = shaking & (self.gravity > 0)
        out = (ctrl, pos, quat, force, gravity_on)
        return tuple(a[0] for a in out) if scalar else out

    def object_forces_world(self, t, mass: float) -> np.ndarray:
        """(T, 3) the total force on the object's COM (tugs rotated by the hand target + weight), N."""
        _, _, quat, force, gravity_on = self.schedule(np.atleast_1d(t))
        rot = quat_to_mat(quat)
        weight = mass * self.gravity
        world = np.einsum("tij,tj->ti", rot, force) * weight
        g = np.asarray(self.gravity_direction, dtype=np.float64)
        g = g / np.linalg.norm(g)
        world += gravity_on[:, None] * weight * g
        return world


@dataclasses.dataclass(frozen=True, eq=False)
class Labels:
    """Labels and graded outcomes of N grasps (all arrays have N rows).

    Attributes:
      success: (N,) bool, held at the end (module docstring of `protocol`).
      initial_collision: (N,) bool, the open gripper penetrated the object (not simulated: a failure).
      simulated: (N,) bool, the grasp was simulated (= not initial_collision).
      contacts_per_side: (N, S) int, geom pairs (finger geom, object piece) in contact (penetrating)
        for each finger side at the end; sides in `sides` order; 0 for grasps not simulated. Pairs,
        not contact points, so both backends count alike (MJX emits up to 4 points per mesh pair,
        the C engine 1).
      sides: (S,) the finger side keys (`scene.finger_geoms`).
      slip_translation: (N,) m, COM displacement in the hand frame, end vs end of closing (NaN if
        not simulated).
      slip_rotation: (N,) rad, rotation in the hand frame, end vs end of closing (NaN if not simulated).
      time_held: (N,) s after the end of closing until the slip first left the bounds (the whole
        disturbance duration when it never did; 0 when not simulated).
      final_relative_pose: (N, 4, 4) the object frame in the hand (gripper base) frame at the end
        (NaN if not simulated); the start value is inverse(grasp).
      protocol_version: `Protocol.version`.
      backend: "c" (or "mjx").
      sim_seconds: wall time of the simulation.
    """

    success: np.ndarray
    initial_collision: np.ndarray
    simulated: np.ndarray
    contacts_per_side: np.ndarray
    sides: tuple[int, ...]
    slip_translation: np.ndarray
    slip_rotation: np.ndarray
    time_held: np.ndarray
    final_relative_pose: np.ndarray
    protocol_version: str
    backend: str
    sim_seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.success)

    @property
    def diverged(self) -> np.ndarray:
        """(N,) bool, simulated grasps whose rollout ended non-finite (`diverged`)."""
        return diverged(self.simulated, self.slip_translation, self.slip_rotation)


# ---- pose helpers shared by the backends (numpy, batched) ---------------------------------------
def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def relative_pose(hand_qpos: np.ndarray, object_qpos: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(..., 4, 4) the object frame (mesh origin) in the hand frame, from free-joint qpos (..., 7)
    of the hand and of the object (whose body frame is its COM, `com` in the object frame)."""
    rh, ph = quat_to_mat(hand_qpos[..., 3:7]), hand_qpos[..., :3]
    ro, po = quat_to_mat(object_qpos[..., 3:7]), object_qpos[..., :3]
    rht = np.swapaxes(rh, -1, -2)
    rot = rht @ ro
    origin = po - np.einsum("...ij,j->...i", ro, np.asarray(com, dtype=np.float64))
    pos = np.einsum("...ij,...j->...i", rht, origin - ph)
    out = np.zeros(rot.shape[:-2] + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = pos
    out[..., 3, 3] = 1.0
    return out


def slip(reference: np.ndarray, pose: np.ndarray, com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slip of `pose` (..., 4, 4) from `reference` (broadcastable), both object-in-hand poses:
    (COM translation in the hand frame (m), rotation angle (rad))."""
    com = np.asarray(com, dtype=np.float64)
    c_ref = np.einsum("...ij,j->...i", reference[..., :3, :3], com) + reference[..., :3, 3]
    c_now = np.einsum("...ij,j->...i", pose[..., :3, :3], com) + pose[..., :3, 3]
    trans = np.linalg.norm(c_now - c_ref, axis=-1)
    delta = np.swapaxes(reference[..., :3, :3], -1, -2) @ pose[..., :3, :3]
    cos = (np.trace(delta, axis1=-2, axis2=-1) - 1.0) / 2.0
    return trans, np.arccos(np.clip(cos, -1.0, 1.0))


def verdict(protocol: Protocol, slip_translation, slip_rotation, contacts_per_side) -> np.ndarray:
    """(N,) bool, the success rule both backends apply to their end-of-protocol outcomes: finite
    slips within `max_slip_translation` (m) and `max_slip_rotation` (rad), and every finger side
    (columns of `contacts_per_side` (N, S)) touching the object. NaN slips fail."""
    trans = np.asarray(slip_translation, dtype=np.float64)
    rot = np.asarray(slip_rotation, dtype=np.float64)
    return (
        np.isfinite(trans)
        & np.isfinite(rot)
        & (np.nan_to_num(trans, nan=np.inf) <= protocol.max_slip_translation)
        & (np.nan_to_num(rot, nan=np.inf) <= protocol.max_slip_rotation)
        & np.all(np.asarray(contacts_per_side) > 0, axis=1)
    )


BACKENDS = ("auto", "c", "mjx")


def resolve_backend(backend: str) -> str:
    """"c" or "mjx" for `backend`; "auto" is MJX when JAX has an accelerator, else the C engine
    (MJX on a CPU is two orders of magnitude slower than `mujoco.rollout`). ValueError if unknown."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use one of {BACKENDS}")
    if backend == "auto":
        import jax

        return "c" if jax.default_backend() == "cpu" else "mjx"
    return backend


def backend_error(backend: str) -> str | None:
    """Why `backend` cannot label grasps here, or None when it can."""
    try:
        resolve_backend(backend)
    except ValueError as err:
        return str(err)
    return None


_CLOSES: set[tuple] = set()  # (gripper digest, ramp, closing time, timestep) that passed


def require_closing(gripper, protocol: Protocol, digest: str | None = None) -> None:
    """procgrip.GripperError unless `gripper` closes in free space within `protocol`'s closing
    phase, at its timestep (`procgrip.check_closing`; once per hand and timing). A hand that
    does not would label every grasp a failure, and those labels would train as real negatives.
    `digest`: the hand's `gripper_digest` when the caller has it (else it is computed here)."""
    import procgrip

    timing = (protocol.close_ramp, protocol.close_time, protocol.timestep)
    key = (digest or gripper_digest(gripper), *timing)
    if key not in _CLOSES:
        procgrip.check_closing(gripper, *timing)
        _CLOSES.add(key)


def _as_poses(poses, collides):
    from mjx_label._src.candidates import Candidates

    if isinstance(poses, Candidates):
        if collides is None and poses.checked:
            collides = poses.collides
        poses = poses.poses
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (N, 4, 4), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("poses contain NaN or inf")
    return poses, collides


def label_grasps(
    gripper,
    obj,
    poses,
    backend: str = "auto",
    protocol: Protocol | None = None,
    key=None,
    threads: int | None = None,
    *,
    collides=None,
    scene=None,
    batch_size: int | None = None,
    max_pieces: int | None = None,
) -> Labels:
    """Label grasp poses of `gripper` (a `procgrip.Gripper`) on `obj` (an `mjx_label.Object`).

    poses: (N, 4, 4) T_obj_grasp (the gripper base frame in the object frame), or a `Candidates`
      (its `collides` flags are then used unless `collides` is given).
    backend: "auto" (MJX on an accelerator, else C), "c" (MuJoCo C, `mujoco.rollout` threaded; the
      reference) or "mjx" (vmapped, jitted; compiles once per gripper and protocol, then any object
      of at most `MAX_PIECES` pieces reuses the compile).
    protocol: the `Protocol` (default `Protocol()`, version `PROTOCOL_VERSION`).
    key: accepted for the API (int or JAX key); the protocol has no randomness, so labels are
      deterministic and the key is unused.
    threads: C backend rollout threads (default: all CPU cores).
    collides: (N,) bool open-gripper collision flags; None recomputes them (`collision_flags`) unless
      `poses` is a `Candidates` whose check ran.
    scene: a `Scene` built with `protocol.scene_options()` to reuse (built once here otherwise).
    batch_size: MJX grasps per compiled call (default: 8192 on an accelerator, 64 on CPU).
    max_pieces: convex pieces in the MJX template (default `MAX_PIECES`); a smaller template
      compiles and runs faster, and objects with more pieces are refused with a clear error.

    Grasps flagged as initial collisions are not simulated and are failures.
    """
    return label_batch(
        gripper, [obj], [poses], backend, protocol, threads=threads,
        collides=[collides], scenes=None if scene is None else [scene], batch_size=batch_size,
        max_pieces=max_pieces,
    )[0]


def label_batch(
    gripper,
    objects,
    poses,
    backend: str = "auto",
    protocol: Protocol | None = None,
    threads: int | None = None,
    *,
    collides=None,
    scenes=None,
    batch_size: int | None = None,
    max_pieces: int | None = None,
) -> list[Labels]:
    """`label_grasps` for several objects of one gripper at once: `poses[i]` on `objects[i]`.

    The MJX backend mixes the grasps of all objects in its batches (one compile for all), so a
    list of objects with few grasps each still fills an accelerator."""
    from mjx_label._src.candidates import collision_flags
    from mjx_label._src.scene import build_scene

    protocol = protocol or Protocol()
    backend = resolve_backend(backend)
    require_closing(gripper, protocol)
    objects = list(objects)
    if len(poses) != len(objects):
        raise ValueError(f"{len(objects)} objects but {len(poses)} pose arrays")
    collides = list(collides) if collides is not None else [None] * len(objects)
    scenes = list(scenes) if scenes is not None else [build_scene(gripper, o, protocol.scene_options()) for o in objects]
    pose_list, flags = [], []
    for scene, ps, fl in zip(scenes, poses, collides):
        ps, fl = _as_poses(ps, fl)
        if fl is None:
            fl = collision_flags(scene, ps) if len(ps) else np.zeros(0, dtype=bool)
        pose_list.append(ps)
        flags.append(np.asarray(fl, dtype=bool).reshape(len(ps)))

    start = time.perf_counter()
    if backend == "c":
        from mjx_label._src.c_backend import simulate

        results = [simulate(s, ps[~fl], protocol, threads=threads) for s, ps, fl in zip(scenes, pose_list, flags)]
    else:
        from mjx_label._src.mjx_backend import labeller

        lab = labeller(gripper, protocol, batch_size, max_pieces)
        results = lab.simulate(scenes, [ps[~fl] for ps, fl in zip(pose_list, flags)])
    seconds = time.perf_counter() - start
    total = max(1, sum(int((~fl).sum()) for fl in flags))
    out = []
    for scene, ps, fl, res in zip(scenes, pose_list, flags, results):
        sides = tuple(int(s) for s in scene.finger_geoms)
        full = empty_outcomes(len(ps), len(sides))
        for k, v in res.items():
            full[k][~fl] = v
        out.append(
            Labels(
                initial_collision=fl,
                simulated=~fl,
                sides=sides,
                protocol_version=protocol.version,
                backend=backend,
                sim_seconds=seconds * int((~fl).sum()) / total,
                **full,
            )
        )
    return out


def empty_outcomes(n: int, n_sides: int) -> dict[str, np.ndarray]:
    """Graded outcomes of n grasps before simulation: failures, no contacts, unknown slip."""
    return {
        "success": np.zeros(n, dtype=bool),
        "contacts_per_side": np.zeros((n, n_sides), dtype=np.int64),
        "slip_translation": np.full(n, np.nan),
        "slip_rotation": np.full(n, np.nan),
        "time_held": np.zeros(n),
        "final_relative_pose": np.full((n, 4, 4), np.nan),
    }
