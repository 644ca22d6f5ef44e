"""Where the MJX labelling time goes: one protocol step of a batch of held grasps, split into
collision detection and the rest (dynamics, constraint assembly, solver, integration).

  python -m experiments.profile_label --family parallel_2f --seed 1 --object 0 --batch 64 --max-pieces 1 8

The batch is B copies of real mid-protocol states: a grasp sampled on the object is simulated by
the C backend to the end of closing, and that state (with its contacts) is put into the MJX
template. For each template size (K object pieces) the script reports the collision pairs,
contact slots and constraint rows MJX carries every step (all of them, touching or not: MJX has
static shapes), the time per grasp-step of `mjx.step` and of kinematics + collision alone, and the
grasps/s that implies for the full protocol. Results as JSON in <out>/profile_label.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from mujoco import mjx

import mjx_label
import procgrip
from mjx_label._src import c_backend, mjx_backend
from mjx_label._src.protocol import Protocol
from mjx_label._src.scene import build_scene, place


def _timed(fn, *args, repeats: int = 5) -> tuple[float, float]:
    """(compile + first call s, median call s)."""
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return first, float(np.median(times))


def held_state(scene, protocol: Protocol, seed: int) -> np.ndarray:
    """qpos + qvel of a sampled grasp at the end of closing (C backend), (nq + nv,)."""
    m = scene.model
    cands = mjx_label.sample_candidates(scene.gripper, scene.obj, 64, seed, scene=scene)
    pose = cands.poses[~cands.collides][0]
    data = mujoco.MjData(m)
    place(scene, data, pose)
    table = c_backend.control_table(scene, protocol)[: protocol.close_steps]
    for row in table:
        mujoco.mj_setState(m, data, row, c_backend.CONTROL_SPEC)
        mujoco.mj_step(m, data)
    return np.concatenate([data.qpos, data.qvel])


def profile(gripper, obj, batch: int, max_pieces: int, seed: int, max_contacts=None) -> dict:
    protocol = Protocol()
    scene = build_scene(gripper, obj, protocol.scene_options())
    template = mjx_backend.template_model(gripper, protocol, max_pieces=max_pieces, max_contacts=max_contacts)
    fields = mjx_backend.object_fields(template, scene)
    convex = list(template.model._impl.mesh_convex)
    for mesh, piece in zip(template.layout[-1], fields.pop("object_convex")):
        convex[mesh] = jax.tree_util.tree_map(jnp.asarray, piece)
    fields["_impl.mesh_convex"] = tuple(convex)
    model = template.model.tree_replace(jax.tree_util.tree_map(jnp.asarray, fields))
    state = held_state(scene, protocol, seed)
    nq = scene.model.nq
    d0 = mjx.make_data(model)
    d0 = d0.replace(qpos=jnp.asarray(state[:nq], jnp.float32), qvel=jnp.asarray(state[nq:], jnp.float32),
                    ctrl=jnp.ones_like(d0.ctrl))
    batch_data = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), d0)

    step = jax.jit(jax.vmap(lambda d: mjx.step(model, d)))
    collide = jax.jit(jax.vmap(lambda d: mjx.collision(model, mjx.kinematics(model, d))))
    out = step(batch_data)
    contact = out._impl.contact
    touching = int(np.sum(np.asarray(contact.dist[0]) < 0))
    first_step, t_step = _timed(step, batch_data)
    first_col, t_col = _timed(collide, batch_data)
    per_step = t_step / batch
    return {
        "gripper": gripper.name,
        "object": obj.name,
        "object_pieces": int(np.sum(obj.piece_mask)),
        "template_pieces": max_pieces,
        "max_contacts": max_contacts,
        "batch": batch,
        "device": str(jax.devices()[0]),
        "gripper_collision_geoms": len(scene.gripper_geoms),
        "contact_slots": int(contact.dist.shape[1]),
        "contacts_touching": touching,
        "constraint_rows": int(out._impl.efc_J.shape[1]),
        "compile_step_s": first_step,
        "compile_collision_s": first_col,
        "step_us_per_grasp": 1e6 * per_step,
        "collision_us_per_grasp": 1e6 * t_col / batch,
        "collision_share": t_col / t_step,
        "implied_grasps_per_s": 1.0 / (per_step * (protocol.nstep + 1)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.profile_label", description=__doc__.splitlines()[0])
    p.add_argument("--family", default="parallel_2f", choices=procgrip.family_names())
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--object", type=int, default=0, help="procedural object index")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--max-pieces", type=int, nargs="+", default=[1, 8])
    p.add_argument("--max-contacts", type=int, nargs="+", default=[0],
                   help="contact points kept per step (0: all slots)")
    p.add_argument("--out", type=Path, default=Path("out/profile_label"))
    args = p.parse_args(argv)
    gripper = procgrip.generate(args.family, args.seed)
    obj = mjx_label.load_object("procedural", args.object)
    rows = [profile(gripper, obj, args.batch, k, args.seed, c or None) for k in args.max_pieces for c in args.max_contacts]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "profile_label.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("| gripper | K | contacts kept | geoms | contact slots | rows | step us/grasp | collision share | implied grasps/s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['gripper']} | {r['template_pieces']} | {r['max_contacts'] or 'all'} | {r['gripper_collision_geoms']} | {r['contact_slots']} | "
              f"{r['constraint_rows']} | {r['step_us_per_grasp']:.1f} | {r['collision_share']:.2f} | "
              f"{r['implied_grasps_per_s']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
