"""mjx_label: objects, antipodal grasp candidates and simulated grasp labels (MJX and MuJoCo C).

The data engine: for any gripper (`procgrip.Gripper`) and any object, sample grasp candidates,
label them by simulating the gripper closing on the object, tugging and shaking it (one protocol,
two backends: MJX for accelerators, MuJoCo C for CPUs and as the reference), and write the results
as resumable shards.

Public surface (objects; metres, kilograms, object frame = the mesh origin):
  Object                    a rigid object: mesh, content hash, mass/COM/inertia from a density,
                            convex collision pieces (`parts` for MuJoCo C; a padded template
                            `pieces (K, V, 3)` + `piece_mask (K,)` + `vertex_mask (K, V)` for MJX),
                            surface samples with normals, `split` ("train"/"test" by hash)
  Object.from_mesh(path, scale=1.0, density=150.0, name=None)
                            a user's obj/stl/ply mesh (CoACD for non-convex meshes, cached on disk)
  load_object(source="procedural", index=0)
                            object `index` of a registered source (deterministic)
  object_sources(), source_size(source)
                            "procedural" (default, unbounded, index = seed), "pybullet_random"
                            (1000 objects from the pybullet wheel: pip install -e .[objects]) and
                            "procedural_large" (unbounded; shapes scaled past the size range, 0.22-
                            0.40 m, mass kept: the objects a hand can be too small for)
  split_of(obj)             "train" or "test" (80/20, fixed by the content hash)
  procedural_kinds()        the procedural kinds; seed % len(kinds) picks one
  ObjectError               raised for bad object input, with a message naming the problem
  MAX_PIECES, MAX_PIECE_VERTICES, NUM_SURFACE_POINTS, DEFAULT_DENSITY,
  LONGEST_EXTENT_MIN, LONGEST_EXTENT_MAX, SHORTEST_EXTENT_MIN
                            template sizes (K = 8, V = 32), samples (N = 2048), 150 kg/m^3 and the
                            graspable size range: longest extent 0.05-0.20 m, shortest >= 0.01 m

Candidates and scenes (grasps are T_obj_grasp: the gripper base frame in the object frame):
  build_scene(gripper, obj, options=None) -> Scene
                            gripper (attached as `gripper/`, dynamic base welded to a mocap) + free
                            object (frame at its COM); `SceneOptions` holds the sim/contact settings
  place(scene, data, grasp) put the object at inverse(grasp), the hand open at the origin
  sample_candidates(gripper, obj, n, key) -> Candidates
                            antipodal (2F) or thumb-on-normal (3F) poses, open-gripper collision flags

Labels (the close / tug / shake protocol, `Protocol`, version `PROTOCOL_VERSION`):
  label_grasps(gripper, obj, poses, backend="auto", protocol=None, key=None, threads=None,
               batch_size=None, max_pieces=None) -> Labels
                            success bits and graded outcomes (initial collision, geom pairs in
                            contact per finger side, slip, time held, final relative pose);
                            backend "c" (mujoco.rollout, threaded), "mjx" (vmap over grasps, scan
                            over time, one compile per gripper: objects enter as data), "auto"
                            (MJX on an accelerator, else C)
  label_batch(gripper, objects, poses, ...) -> list[Labels]
                            the same for several objects of one gripper; MJX mixes them in batches

Shards and the labelling job (`shards`, `run` module docstrings: format, hash, resume):
  write_shard(path, payload) -> sha256, read_shard(path, verify=True) -> dict
                            one .npz per (gripper, object chunk), payload sha256 inside, atomic
  ShardError                a shard is missing, truncated or corrupted (the message names the file)
  diverged(simulated, slip_translation, slip_rotation) -> (N,) bool
                            rollouts that ended non-finite: failures in the shards, left out of
                            training, counted in run summaries (`Labels.diverged` too)
  label_run(out_dir, grippers, objects, grasps_per_pair, seed, backend="auto", objects_per_shard=10)
                            the resumable job: shards + manifest.json + summary.json (throughput,
                            compiles, positives per family); under jax.distributed each process
                            labels its share of the work list into the same folder
  merge_manifests(out_dir)  checks every process's manifest and writes merged_manifest.json

Free bodies must be simulated with their frame at the COM: put the body at `obj.com` and offset
the piece geoms by `-obj.com`; grasps stay in the object frame.
"""

# Names resolve on first use (PEP 562), so `from mjx_label import read_shard` (the training data
# path, gxjax) loads numpy only, not mujoco; everything else imports what it needs when touched.
_LAZY = {
    "Candidates": "candidates",
    "sample_candidates": "candidates",
    "ObjectError": "errors",
    "DEFAULT_DENSITY": "objects",
    "LONGEST_EXTENT_MAX": "objects",
    "LONGEST_EXTENT_MIN": "objects",
    "MAX_PIECE_VERTICES": "objects",
    "MAX_PIECES": "objects",
    "NUM_SURFACE_POINTS": "objects",
    "SHORTEST_EXTENT_MIN": "objects",
    "Object": "objects",
    "split_of": "objects",
    "PROTOCOL_VERSION": "protocol",
    "Labels": "protocol",
    "Protocol": "protocol",
    "label_batch": "protocol",
    "label_grasps": "protocol",
    "label_run": "run",
    "merge_manifests": "run",
    "Scene": "scene",
    "SceneOptions": "scene",
    "build_scene": "scene",
    "place": "scene",
    "ShardError": "shards",
    "diverged": "shards",
    "read_shard": "shards",
    "write_shard": "shards",
    "load_object": "sources",
    "object_sources": "sources",
    "source_size": "sources",
}


def __getattr__(name: str):
    if name == "procedural_kinds":
        return procedural_kinds
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mjx_label' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"mjx_label._src.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)


def procedural_kinds() -> tuple[str, ...]:
    """The procedural object kinds, in seed order (`load_object("procedural", s)` builds `kinds[s % n]`)."""
    from mjx_label._src.procedural import KINDS

    return KINDS


__all__ = [
    "DEFAULT_DENSITY",
    "LONGEST_EXTENT_MAX",
    "LONGEST_EXTENT_MIN",
    "MAX_PIECES",
    "MAX_PIECE_VERTICES",
    "NUM_SURFACE_POINTS",
    "PROTOCOL_VERSION",
    "SHORTEST_EXTENT_MIN",
    "Candidates",
    "Labels",
    "Object",
    "ObjectError",
    "Protocol",
    "Scene",
    "SceneOptions",
    "ShardError",
    "build_scene",
    "diverged",
    "label_batch",
    "label_grasps",
    "label_run",
    "load_object",
    "merge_manifests",
    "object_sources",
    "place",
    "procedural_kinds",
    "read_shard",
    "sample_candidates",
    "source_size",
    "split_of",
    "write_shard",
]
