"""gxjax data loader on synthetic shards (boxes with known grasps; no simulator): shapes, determinism,
process slices, the split, partial views, augmentation, kappa, corruption, the discriminator mix."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from gxjax._src.data import (
    FAMILIES,
    DataConfig,
    GraspDataset,
    mean_spacing,
    mix_counts,
    partial_view,
)
import mjx_label
from mjx_label import ShardError, split_of, write_shard

# Open box 8 x 2 x 4 cm centred 10 cm up the approach axis; half-open box half as wide.
DESCRIPTOR = np.array([0.08, 0.02, 0.04, 0, 0, 0.10, 0.04, 0.02, 0.04, 0, 0, 0.10], np.float32)
GRASPS_PER_PAIR = 40


def _hashes(split, n):
    out, i = [], 0
    while len(out) < n:
        h = hashlib.sha256(f"obj{i}".encode()).hexdigest()
        if split_of(h) == split:
            out.append(h)
        i += 1
    return out


TRAIN, TEST = _hashes("train", 4), _hashes("test", 3)
# Box half sizes and centres (object frame) per object hash; centres off the origin on purpose.
BOXES = {h: (np.array([0.05, 0.03, 0.02]) * (1 + 0.1 * i), np.array([0.01, -0.02, 0.03]) * i)
         for i, h in enumerate(TRAIN + TEST)}


def box_surface(half, centre, n=2048, seed=0):
    rng = np.random.default_rng(seed)
    area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
    face = rng.choice(6, n, p=area / area.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    points = rng.uniform(-half, half, (n, 3))
    points[np.arange(n), axis] = sign * half[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return points + centre, normals


def grasps_on(points, normals, n, rng):
    """Grasps approaching surface points along -normal, the open box centred on the point."""
    idx = rng.choice(len(points), n)
    z = -normals[idx]
    x = np.cross(z, rng.normal(size=(n, 3)))
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = np.stack([x, np.cross(z, x), z], -1)
    T[:, :3, 3] = points[idx] - 0.10 * z
    return T.astype(np.float32)


def _payload(gripper, family, hashes, seed, p_success):
    rng = np.random.default_rng(seed)
    m, n = len(hashes), GRASPS_PER_PAIR * len(hashes)
    surfaces = [box_surface(*BOXES[h], seed=k) for k, h in enumerate(hashes)]
    poses = np.concatenate([grasps_on(*s, GRASPS_PER_PAIR, rng) for s in surfaces])
    success = np.concatenate([rng.random(GRASPS_PER_PAIR) < p for p in p_success])
    return {
        "poses": poses,
        "success": success,
        "initial_collision": np.zeros(n, bool),
        "simulated": np.ones(n, bool),
        "contacts_per_side": np.zeros((n, 2), np.int16),
        "sides": np.array([-1, 1], np.int8),
        "slip_translation": np.zeros(n, np.float32),
        "slip_rotation": np.zeros(n, np.float32),
        "time_held": np.zeros(n, np.float32),
        "final_relative_pose": np.tile(np.eye(4, dtype=np.float32), (n, 1, 1)),
        "object_index": np.repeat(np.arange(m), GRASPS_PER_PAIR).astype(np.int32),
        "gripper_descriptor": DESCRIPTOR,
        "object_names": np.array([f"box{h[:6]}" for h in hashes]),
        "object_hashes": np.array(hashes),
        "surface_points": np.stack([s[0] for s in surfaces]).astype(np.float32),
        "surface_normals": np.stack([s[1] for s in surfaces]).astype(np.float32),
        "meta": {"gripper_name": gripper, "gripper_family": family, "seed": seed, "protocol_version": "test"},
    }


# (file, gripper, family, hashes, success probability per object); TRAIN[1] has no positives.
SHARDS = [
    ("g0000_par_o00000-00003.npz", "par", "parallel_2f", [TRAIN[0], TRAIN[1], TEST[0]], [0.5, 0.0, 0.5]),
    ("g0000_par_o00003-00005.npz", "par", "parallel_2f", [TRAIN[3], TEST[2]], [0.6, 0.4]),
    ("g0001_rev3_o00000-00003.npz", "rev3", "revolute_3f", [TRAIN[0], TRAIN[2], TEST[1]], [0.3, 0.5, 0.5]),
]
ONPOLICY = [("onpolicy_par.npz", "par", "parallel_2f", [TRAIN[0], TRAIN[3]], [0.5, 0.5])]


def _write(folder, specs, seed0):
    folder.mkdir()
    payloads, records = {}, []
    for k, (file, gripper, family, hashes, p) in enumerate(specs):
        payload = _payload(gripper, family, hashes, seed0 + k, p)
        digest = write_shard(folder / file, payload)
        payloads[file] = payload
        records.append({"file": file, "gripper": gripper, "family": family, "grasps": len(payload["success"]),
                        "positives": int(payload["success"].sum()), "sha256": digest, "status": "labelled"})
    (folder / "manifest.json").write_text(json.dumps({"complete": True, "shards": records}))
    return payloads


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    payloads = _write(root / "data", SHARDS, 0)
    onpolicy = _write(root / "onpolicy", ONPOLICY, 100)
    return root, payloads, onpolicy


def _cfg(**kw):
    return dataclasses.replace(DataConfig.ci(), **kw)


def _pair_poses(payloads, shard_path, m):
    p = payloads[shard_path.rsplit("/", 1)[-1]]
    mine = p["object_index"] == m
    return p["poses"][mine].astype(np.float64), p["success"][mine]


def _to_object_frame(batch, b):
    """Points (P, 3), grasps (G, 4, 4), camera (3,) of example b back in the object frame."""
    R, c = batch["rotation"][b].astype(np.float64), batch["centre"][b].astype(np.float64)
    points = (batch["points"][b] + c) @ R
    grasps = batch["grasps"][b].astype(np.float64)
    grasps[:, :3, 3] += c
    grasps[:, :3, :] = np.einsum("ji,njk->nik", R, grasps[:, :3, :])
    return points, grasps, (batch["camera"][b] + c) @ R


def _match(grasps, poses, tol=1e-5):
    """(G,) index of the equal pose in `poses`, -1 if none."""
    d = np.abs(grasps[:, None, :3, :] - poses[None, :, :3, :]).max(axis=(-1, -2))
    return np.where(d.min(axis=1) < tol, d.argmin(axis=1), -1)


def _box_normals(points, h):
    half, centre = BOXES[h]
    q = (points - centre) / half
    axis = np.argmax(np.abs(q), axis=1)
    n = np.zeros_like(points)
    n[np.arange(len(points)), axis] = np.sign(q[np.arange(len(points)), axis])
    return n, np.abs(q).max(axis=1)


def _hash_of(root):
    """(shard path, object index) -> object hash."""
    return {(str(root / "data" / f), m): h for f, _, _, hs, _ in SHARDS for m, h in enumerate(hs)}


# ---------------------------------------------------------------------------------------------


def test_presets_and_validation():
    for preset in (DataConfig.ci(), DataConfig.small(), DataConfig.full()):
        assert preset.partial_fraction == 0.5 and preset.table_fraction == 0.25
        assert preset.camera_distance == (0.3, 0.6) and preset.discriminator_mix == (0.25, 0.24, 0.01, 0.25, 0.25)
    full = DataConfig.full()
    assert (full.objects_per_batch, full.grasps_per_object, full.discriminator_grasps_per_object) == (8, 500, 300)
    with pytest.raises(ValueError, match="discriminator_mix"):
        DataConfig(discriminator_mix=(0.5, 0.5, 0.5, 0.0, 0.0))
    with pytest.raises(ValueError, match="split"):
        DataConfig(split="valid")


def test_mix_counts():
    np.testing.assert_array_equal(mix_counts(300, (0.25, 0.24, 0.01, 0.25, 0.25), [1] * 5), [75, 72, 3, 75, 75])
    np.testing.assert_array_equal(mix_counts(100, (0.25, 0.24, 0.01, 0.25, 0.25), [1, 1, 1, 0, 0]), [50, 48, 2, 0, 0])
    np.testing.assert_array_equal(mix_counts(100, (0.25, 0.24, 0.01, 0.25, 0.25), [0, 1, 1, 0, 0]), [0, 96, 4, 0, 0])
    for total in (1, 7, 16, 33):
        assert mix_counts(total, (0.25, 0.24, 0.01, 0.25, 0.25), [1, 1, 1, 1, 0]).sum() == total


def test_shapes_and_dtypes(data):
    root, _, _ = data
    cfg = DataConfig.ci()
    ds = GraspDataset(root / "data", config=cfg)
    B, G, P = cfg.objects_per_batch, cfg.grasps_per_object, cfg.num_points
    gen = ds.generator_batch(0)
    want = {"points": ((B, P, 3), np.float32), "centre": ((B, 3), np.float32), "rotation": ((B, 3, 3), np.float32),
            "camera": ((B, 3), np.float32), "grasps": ((B, G, 4, 4), np.float32),
            "descriptor": ((B, 12), np.float32), "family": ((B,), np.int32), "pair": ((B,), np.int32)}
    assert {k: (v.shape, v.dtype) for k, v in gen.items()} == want
    dis = ds.discriminator_batch(0)
    Gd = cfg.discriminator_grasps_per_object
    want.update({"grasps": ((B, Gd, 4, 4), np.float32), "labels": ((B, Gd), np.float32), "source": ((B, Gd), np.int8)})
    assert {k: (v.shape, v.dtype) for k, v in dis.items()} == want
    np.testing.assert_allclose(gen["points"].mean(axis=1), 0, atol=1e-6)  # centred on the cloud mean
    np.testing.assert_array_equal(gen["descriptor"], np.tile(DESCRIPTOR, (B, 1)))
    assert set(gen["family"]) <= {FAMILIES.index("parallel_2f"), FAMILIES.index("revolute_3f")}
    for b in range(B):
        R = gen["rotation"][b]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
        np.testing.assert_allclose(gen["grasps"][b, :, 3], np.tile([0, 0, 0, 1], (G, 1)), atol=1e-6)


def test_deterministic_and_restart(data):
    root, _, _ = data
    a = GraspDataset(root / "data", config=_cfg(), seed=7)
    run = {s: (a.generator_batch(s), a.discriminator_batch(s)) for s in range(6)}
    b = GraspDataset(root / "data", config=_cfg(), seed=7)  # a restarted run, starting at step 4
    for s in (4, 5, 2):
        for got, want in zip((b.generator_batch(s), b.discriminator_batch(s)), run[s]):
            assert got.keys() == want.keys()
            for k in want:
                np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    assert not np.array_equal(run[0][0]["points"], run[1][0]["points"])
    other = GraspDataset(root / "data", config=_cfg(), seed=8).generator_batch(0)
    assert not np.array_equal(other["points"], run[0][0]["points"])
    # every pair is visited once per epoch: 4 pairs with positives, 2 per batch
    seen = np.concatenate([run[s][0]["pair"] for s in (0, 1)])
    assert sorted(seen) == sorted(set(seen)) and len(seen) == 4


def test_process_slices_disjoint_and_covering(data):
    root, _, _ = data
    whole = GraspDataset(root / "data", config=_cfg())
    slices = [GraspDataset(root / "data", process_index=i, process_count=3, config=_cfg()) for i in range(3)]
    parts = [set(s.pairs) for s in slices]
    assert sum(len(p) for p in parts) == len(whole.pairs) == 5
    assert set().union(*parts) == set(whole.pairs)
    assert all(not (parts[i] & parts[j]) for i in range(3) for j in range(i + 1, 3))
    assert all(s.kappa == whole.kappa and s.num_pairs == whole.num_pairs for s in slices)
    for s in slices:
        batch = s.discriminator_batch(0)
        assert {s.pairs[i] for i in batch["pair"]} <= set(s.pairs)
    with pytest.raises(ValueError, match="process_index"):
        GraspDataset(root / "data", process_index=3, process_count=3)


def test_split_by_hash(data):
    root, payloads, _ = data
    train = GraspDataset(root / "data", config=_cfg())
    test = GraspDataset(root / "data", split="test", config=_cfg())
    assert test.split == "test" and GraspDataset(root / "data", config=_cfg(split="test")).pairs == test.pairs
    hash_of = _hash_of(root)
    assert {hash_of[p] for p in train.pairs} == set(TRAIN)
    assert {hash_of[p] for p in test.pairs} == set(TEST)
    assert len(train.pairs) + len(test.pairs) == len(hash_of)
    assert (train.num_pairs, train.num_objects, train.num_grippers) == (5, 4, 2)
    assert (test.num_pairs, test.num_objects, test.num_grippers) == (3, 3, 2)
    pos = sum(int(payloads[f]["success"][payloads[f]["object_index"] == m].sum())
              for f, _, _, hs, _ in SHARDS for m, h in enumerate(hs) if h in TRAIN)
    assert train.num_grasps == 5 * GRASPS_PER_PAIR and train.num_positives == pos
    assert train.gripper_names == ("par", "rev3")
    np.testing.assert_array_equal(train.gripper_families, [0, 2])
    np.testing.assert_array_equal(train.gripper_descriptors, np.stack([DESCRIPTOR] * 2))


def test_kappa_matches_hand_computation(data):
    root, payloads, _ = data
    for split, hashes in (("train", TRAIN), ("test", TEST)):
        extents = []
        for f, _, _, hs, _ in SHARDS:
            p = payloads[f]
            for m, h in enumerate(hs):
                t = p["poses"][(p["object_index"] == m) & p["success"], :3, 3].astype(np.float64)
                if h in hashes and len(t):
                    extents += list(t.max(axis=0) - t.min(axis=0))
        want = 1.0 / np.mean(extents)
        assert GraspDataset(root / "data", split=split).kappa == pytest.approx(want, rel=1e-9)
        assert 2 < want < 20  # grasp bases span about the box size plus twice the 10 cm depth


def test_partial_view_box_from_above():
    half = np.array([0.05, 0.03, 0.02])
    points, normals = box_surface(half, np.zeros(3))
    pixel = 4 * mean_spacing(points)
    seen = partial_view(points, normals, np.array([0.0, 0.0, 0.4]), pixel)
    top = normals[:, 2] > 0.5
    assert not seen[~top].any()  # no -Z face, no side face (their normals do not face the camera)
    assert seen[top].mean() > 0.97
    oblique = partial_view(points, normals, np.array([0.3, 0.2, 0.25]), pixel)
    assert 0 < oblique.sum() < len(points)
    assert not oblique[np.any(normals < -0.5, axis=1)].any()  # only the +X, +Y, +Z faces are in view
    assert oblique[np.any(normals > 0.5, axis=1)].mean() > 0.9


def test_partial_view_occlusion():
    h = 0.0025
    upper, lower = (np.stack(np.meshgrid(*[np.arange(-half + h / 2, half, h)] * 2), -1).reshape(-1, 2)
                    for half in (0.03, 0.06))
    points = np.concatenate([np.c_[upper, np.full(len(upper), 0.05)], np.c_[lower, np.zeros(len(lower))]])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    seen = partial_view(points, normals, np.array([0.0, 0.0, 0.4]), 4 * mean_spacing(points))
    seen_lower, r = seen[len(upper):], np.abs(lower).max(axis=1)
    assert seen[: len(upper)].all()
    assert not seen_lower[r < 0.025].any()  # hidden under the upper plate (its shadow reaches 3.4 cm)
    assert seen_lower[r > 0.045].all()


def test_partial_clouds_face_the_camera(data):
    root, _, _ = data
    ds = GraspDataset(root / "data", config=_cfg(partial_fraction=1.0, table_fraction=0.0, point_noise=0.0,
                                                 num_points=512))
    hash_of = _hash_of(root)
    for step in range(4):
        batch = ds.discriminator_batch(step)
        for b in range(len(batch["pair"])):
            points, _, camera = _to_object_frame(batch, b)
            n, q = _box_normals(points, hash_of[ds.pairs[batch["pair"][b]]])
            np.testing.assert_allclose(q, 1.0, atol=1e-4)  # on the box surface
            assert np.all(np.sum(n * (camera - points), axis=1) > 0)
            assert len(np.unique(n, axis=0)) <= 3  # a box shows at most three faces
            assert len(np.unique(points.round(6), axis=0)) < 2048
            assert 0.3 - 1e-4 <= np.linalg.norm(camera - BOXES[hash_of[ds.pairs[batch["pair"][b]]]][1]) <= 0.6 + 1e-4


def test_table_views(data):
    root, _, _ = data
    margin = 0.01
    ds = GraspDataset(root / "data", config=_cfg(partial_fraction=1.0, table_fraction=1.0, point_noise=0.0,
                                                 rotation_augmentation=False, num_points=1024, table_margin=margin))
    hash_of = _hash_of(root)
    batch = ds.generator_batch(0)
    for b in range(len(batch["pair"])):
        h = hash_of[ds.pairs[batch["pair"][b]]]
        half, centre = BOXES[h]
        points, _, camera = _to_object_frame(batch, b)
        floor = centre[2] - half[2]
        on_table = np.abs(points[:, 2] - floor) < 1e-5
        outside = np.any(np.abs(points[:, :2] - centre[:2]) > half[:2] + 1e-5, axis=1)
        assert (on_table & outside).sum() > 10
        assert np.all(np.abs(points[on_table, :2] - centre[:2]) <= half[:2] + margin + 1e-5)
        n, q = _box_normals(points[~on_table], h)
        np.testing.assert_allclose(q, 1.0, atol=1e-4)
        assert np.all(np.sum(n * (camera - points[~on_table]), axis=1) > 0)
        assert camera[2] - floor > 0.3 * np.sin(np.radians(15)) - 1e-4


def test_augmentation_keeps_grasps_attached(data):
    root, _, _ = data
    plain = GraspDataset(root / "data", config=_cfg(point_noise=0.0, rotation_augmentation=False))
    rotated = GraspDataset(root / "data", config=_cfg(point_noise=0.0))
    for step in range(3):
        a, b = plain.generator_batch(step), rotated.generator_batch(step)
        np.testing.assert_array_equal(np.isnan(a["camera"]), np.isnan(b["camera"]))
        assert not np.allclose(b["rotation"], np.eye(3), atol=1e-3)
        for k in range(len(a["pair"])):
            local = []
            for batch in (a, b):
                pts, g = batch["points"][k].astype(np.float64), batch["grasps"][k].astype(np.float64)
                nearest = pts[np.argmin(((g[:, None, :3, 3] - pts[None]) ** 2).sum(-1), axis=1)]
                local.append(np.einsum("nji,nj->ni", g[:, :3, :3], nearest - g[:, :3, 3]))
            np.testing.assert_allclose(local[0], local[1], atol=2e-5)
            assert not np.allclose(a["points"][k], b["points"][k], atol=1e-3)


def test_corrupted_shard_raises(data, tmp_path):
    root, _, _ = data
    copy = tmp_path / "data"
    shutil.copytree(root / "data", copy)
    victim = copy / SHARDS[1][0]
    raw = bytearray(victim.read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 4] = bytes(x ^ 0xFF for x in raw[len(raw) // 2 : len(raw) // 2 + 4])
    victim.write_bytes(bytes(raw))
    with pytest.raises(ShardError, match=SHARDS[1][0]):
        GraspDataset(copy)
    # a valid shard that is not the one the manifest lists is refused too
    shutil.copy(root / "data" / SHARDS[0][0], victim)
    with pytest.raises(ShardError, match="manifest"):
        GraspDataset(copy)


def _check_discriminator(ds, root, payloads, onpolicy, steps):
    hash_of, counts = _hash_of(root), {}
    for step in steps:
        batch = ds.discriminator_batch(step)
        np.testing.assert_array_equal(batch["labels"], np.isin(batch["source"], (0, 3)))
        for b in range(len(batch["pair"])):
            shard, m = ds.pairs[batch["pair"][b]]
            _, grasps, _ = _to_object_frame(batch, b)
            src = batch["source"][b]
            poses, success = _pair_poses(payloads, shard, m)
            found = _match(grasps, poses)
            assert np.all((found >= 0) == np.isin(src, (0, 1)))
            np.testing.assert_array_equal(success[found[found >= 0]], src[found >= 0] == 0)
            gen = np.isin(src, (3, 4))
            if gen.any():
                h = hash_of[(shard, m)]
                payload = onpolicy[ONPOLICY[0][0]]
                mine = payload["object_index"] == list(payload["object_hashes"]).index(h)
                hit = _match(grasps[gen], payload["poses"][mine].astype(np.float64))
                assert np.all(hit >= 0)
                np.testing.assert_array_equal(payload["success"][mine][hit], src[gen] == 3)
            free = grasps[src == 2]
            half, centre = BOXES[hash_of[(shard, m)]]
            radius = np.linalg.norm(half) + ds.config.free_space_margin
            assert np.all(np.linalg.norm(free[:, :3, 3] - centre, axis=1) <= radius + 1e-5)
            counts[(shard, m)] = tuple(np.bincount(src, minlength=5))
    return counts


def test_discriminator_labels_and_mix(data):
    root, payloads, onpolicy = data
    ds = GraspDataset(root / "data", config=_cfg(discriminator_grasps_per_object=100, point_noise=0.0))
    counts = _check_discriminator(ds, root, payloads, onpolicy, range(5))
    no_positives = (str(root / "data" / SHARDS[0][0]), 1)
    assert set(counts) == set(ds.pairs)
    assert counts.pop(no_positives) == (0, 96, 4, 0, 0)  # renormalised without positives
    assert set(counts.values()) == {(50, 48, 2, 0, 0)}  # renormalised without on-generator data


def test_discriminator_with_onpolicy_data(data):
    root, payloads, onpolicy = data
    ds = GraspDataset(root / "data", config=_cfg(discriminator_grasps_per_object=100, point_noise=0.0),
                      onpolicy_dirs=[root / "onpolicy"])
    counts = _check_discriminator(ds, root, payloads, onpolicy, range(5))
    with_gen = {(str(root / "data" / f), m) for f, g, _, hs, _ in SHARDS for m, h in enumerate(hs)
                if g == "par" and h in (TRAIN[0], TRAIN[3])}
    assert {counts[p] for p in with_gen} == {(25, 24, 1, 25, 25)}
    assert {counts[p] for p in set(counts) - with_gen} == {(50, 48, 2, 0, 0), (0, 96, 4, 0, 0)}


def test_generator_batches_hold_visible_positives(data):
    root, payloads, _ = data
    ds = GraspDataset(root / "data", config=_cfg(point_noise=0.0, grasps_per_object=24, partial_fraction=0.75))
    no_positives = ds.pairs.index((str(root / "data" / SHARDS[0][0]), 1))
    partial_seen = 0
    for step in range(8):
        batch = ds.generator_batch(step)
        assert no_positives not in batch["pair"]
        for b in range(len(batch["pair"])):
            points, grasps, camera = _to_object_frame(batch, b)
            poses, success = _pair_poses(payloads, *ds.pairs[batch["pair"][b]])
            found = _match(grasps, poses)
            assert np.all(found >= 0) and np.all(success[found])
            if np.all(np.isfinite(camera)):
                partial_seen += 1
                local = np.einsum("nji,npj->npi", grasps[:, :3, :3], points[None] - grasps[:, None, :3, 3])
                inside = np.all(np.abs(local - DESCRIPTOR[3:6]) <= DESCRIPTOR[:3] / 2 + 1e-6, axis=-1)
                assert inside.any(axis=1).all()
    assert partial_seen >= 4


def test_loading_does_not_import_mujoco(data):
    root, _, _ = data
    code = (
        "import sys\n"
        "from gxjax._src.data import DataConfig, GraspDataset\n"
        f"ds = GraspDataset({str(root / 'data')!r}, config=DataConfig.ci(), onpolicy_dirs=[{str(root / 'onpolicy')!r}])\n"
        "ds.generator_batch(0); ds.discriminator_batch(0)\n"
        "assert 'mujoco' not in sys.modules, 'mujoco was imported'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_diverged_rollouts_are_not_negatives(data, tmp_path):
    """A rollout that ended non-finite is labelled a failure in its shard, but it says nothing about
    the grasp: the loader leaves it out of the negatives and counts it."""
    root, payloads, _ = data
    full = GraspDataset(root / "data", config=_cfg())
    specs = [SHARDS[0]]
    payload = dict(payloads[SHARDS[0][0]])
    failures = np.flatnonzero(~payload["success"] & (payload["object_index"] == 0))[:3]
    for key in ("slip_translation", "slip_rotation"):
        payload[key] = payload[key].copy()
        payload[key][failures] = np.nan
    folder = tmp_path / "data"
    folder.mkdir()
    for file, *_ in SHARDS:
        p = payload if file == specs[0][0] else payloads[file]
        write_shard(folder / file, p)
    ds = GraspDataset(folder, config=_cfg())
    assert mjx_label.diverged(payload["simulated"], payload["slip_translation"], payload["slip_rotation"]).sum() == 3
    assert ds.num_diverged == 3 and full.num_diverged == 0
    assert ds.num_grasps == full.num_grasps - 3 and ds.num_positives == full.num_positives
    pair = next(p for p in ds._pairs if p.shard.endswith(SHARDS[0][0]) and p.object_index == 0)
    before = next(p for p in full._pairs if p.shard.endswith(SHARDS[0][0]) and p.object_index == 0)
    assert len(pair.negatives) == len(before.negatives) - 3
    for pose in payload["poses"][failures]:
        assert not np.any(np.all(np.isclose(pair.negatives, pose, atol=1e-7), axis=(1, 2)))


def test_worker_processes_build_the_same_batches(data):
    """Batches built ahead in spawned worker processes are the ones the loader builds itself."""
    from gxjax._src.data import prefetched_batches

    root, _, _ = data
    ds = GraspDataset(root / "data", "train", config=_cfg(), seed=3)
    here = list(prefetched_batches(ds, 2, 6, workers=0))
    there = list(prefetched_batches(ds, 2, 6, workers=2))
    assert len(here) == len(there) == 4
    for (g0, d0), (g1, d1) in zip(here, there):
        assert g0.keys() == g1.keys() and d0.keys() == d1.keys()
        for a, b in [(g0[k], g1[k]) for k in g0] + [(d0[k], d1[k]) for k in d0]:
            np.testing.assert_array_equal(a, b)
