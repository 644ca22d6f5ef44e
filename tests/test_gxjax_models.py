"""gxjax models: shapes, frames and invariances of generate/score, the losses (hard mining against
NumPy, overfitting a fixed batch with AdamW), gradients confined to one network, no retrace under
jit, and the full preset's parameter counts. Tiny `ci` shapes on CPU.

XLA compilation, not running, is what costs here (about 5 s per program on two busy cores), so the
tests share a few jitted programs of one batch shape and compile them without LLVM optimisation.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from gxjax._src import se3
from gxjax._src.encoders import GRIPPER_ENCODINGS
from gxjax._src.models import (
    Denoiser,
    ModelConfig,
    _SplitDense,
    discriminator_loss,
    generate,
    generator_loss,
    grasp_occupancy,
    init_params,
    score,
    shared_centres,
)

CFG = ModelConfig.ci()
B, P, G = 2, 64, 7  # 14 grasps: the hard-mining k = int(0.75 * 14) = 10 rounds down
NUM_SAMPLES = 16
KAPPA_GEN, KAPPA_DISC = 3.0, 2.5
FRANKA = np.array([0.08, 0.018, 0.018, 0, 0, 0.1, 0.04, 0.018, 0.018, 0, 0, 0.1], np.float32)
WIDE = np.array([0.14, 0.03, 0.04, 0, 0, 0.16, 0.07, 0.03, 0.05, 0, 0, 0.15], np.float32)
jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})


def make_batch(seed):
    """Centred clouds (anisotropic Gaussian blobs, a few cm), random grasps within 10 cm, labels."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(B, P, 3)) * np.array([0.05, 0.03, 0.02])
    pts -= pts.mean(axis=1, keepdims=True)
    T = np.tile(np.eye(4), (B, G, 1, 1))
    T[..., :3, :3] = np.asarray(se3.random_rotation(jax.random.key(seed), (B, G)))
    T[..., :3, 3] = rng.uniform(-0.1, 0.1, size=(B, G, 3))
    # A learnable rule: success when the approach axis (+Z) points towards the cloud's centre.
    labels = (np.einsum("bgi,bgi->bg", T[..., :3, 2], -T[..., :3, 3]) > 0).astype(np.float32)
    return {
        "points": pts.astype(np.float32),
        "grasps": T.astype(np.float32),
        "descriptor": np.stack([FRANKA, WIDE]),
        "family": np.array([0, 1], np.int32),
        "labels": labels,
    }


@pytest.fixture(scope="module")
def params():
    return jit(lambda key: init_params(CFG, key, KAPPA_GEN, KAPPA_DISC))(jax.random.key(0))


OPT = optax.adamw(1e-2, weight_decay=0.05)


@pytest.fixture(scope="module")
def fns():
    """The module's jitted programs; each records its trace signatures in `traces`."""
    traces = {"generate": [], "generator": [], "discriminator": [], "score": [], "denoiser": []}

    @functools.partial(jit, static_argnames=("num_grasps",))
    def gen(params, points, descriptor, family, key, num_grasps):
        traces["generate"].append((points.shape, num_grasps))
        return generate(params, CFG, points, descriptor, family, key, num_grasps)

    @jit
    def sc(params, points, descriptor, family, grasps):
        traces["score"].append(grasps.shape)
        return score(params, CFG, points, descriptor, family, grasps)

    @jit
    def den(variables, points, descriptor, family, x, t):
        traces["denoiser"].append(x.shape)
        return Denoiser(CFG).apply(variables, points, descriptor, family, x, t)

    def make_step(net):
        """The usage `models.py` documents: grads of the whole dict, AdamW on one network's subtree."""

        def loss_fn(params, batch, key):
            if net == "generator":
                return generator_loss(params, CFG, batch, key)
            return discriminator_loss(params, CFG, batch)

        @jit
        def step(params, opt_state, batch, key):
            traces[net].append(batch["grasps"].shape)
            (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch, key)
            updates, opt_state = OPT.update(grads[net], opt_state, params[net])
            params = {**params, net: optax.apply_updates(params[net], updates)}
            return params, opt_state, loss, aux, grads

        return step

    return {"generate": gen, "score": sc, "denoiser": den, "generator": make_step("generator"),
            "discriminator": make_step("discriminator"), "traces": traces}


# --------------------------------------------------------------------------------------- config


def test_presets_and_validation():
    for cfg in (ModelConfig.ci(), ModelConfig.small(), ModelConfig.full()):
        hash(cfg)  # a static jit argument
        assert cfg.diffusion.num_steps == 20 and cfg.hard_fraction == 0.75
    full = ModelConfig.full()
    assert (full.time_embed_dim, full.time_hidden_dim, full.pose_embed_dim, full.gripper_width) == (512, 2048, 512, 512)
    with pytest.raises(ValueError, match="gripper encoding"):
        ModelConfig(gripper_encoding="tsdf")
    with pytest.raises(ValueError, match="hard_fraction"):
        ModelConfig(hard_fraction=0.0)
    with pytest.raises(ValueError, match="kappa_gen"):
        init_params(CFG, jax.random.key(0), -1.0, 1.0)


def test_full_parameter_counts():
    shapes = jax.eval_shape(lambda k: init_params(ModelConfig.full(), k, 3.27, 3.27), jax.random.key(0))

    def count(tree):
        return sum(x.size for x in jax.tree.leaves(tree))

    gen, disc = shapes["generator"]["params"], shapes["discriminator"]["params"]
    print(f"\nfull generator {count(gen):,} (object encoder {count(gen['object_encoder']):,}, gripper "
          f"{count(gen['gripper_encoder']):,}); discriminator {count(disc):,}; total {count(shapes):,}")
    assert 2.2e6 < count(gen["object_encoder"]) < 2.6e6  # REFERENCE.md: about 2.4M
    assert 5.2e5 < count(gen["gripper_encoder"]) < 5.4e5
    # Head on D = 2048: 2048*1024 + 1024*512 + 512*6 weights plus biases; time MLP 512-2048-512.
    assert count(gen["head_in"]) + count(gen["head_mid"]) + count(gen["head_out"]) == 2_626_054
    assert count(gen["time_hidden"]) + count(gen["time_out"]) == 2_099_712
    # Discriminator head on D = 256 (pose) + 512 (object) + 512 (gripper) + 128 (local view) = 1408
    # -> 704 -> 352 -> 1; the view's MLP 512 -> 128 -> 128.
    assert disc["head_in"]["kernel"].shape == (1408, 704) and disc["head_out"]["kernel"].shape == (352, 1)
    assert count(disc["local_hidden"]) + count(disc["local_out"]) == 512 * 128 + 128 + 128 * 128 + 128
    assert 7e6 < count(gen) < 9e6 and 3e6 < count(disc) < 5e6
    assert shapes["kappa_gen"].shape == () and shapes["kappa_disc"].dtype == jnp.float32


@pytest.mark.parametrize("encoding", GRIPPER_ENCODINGS)
def test_every_gripper_encoding_wires_through(encoding):
    """Shapes only (eval_shape, no compile): every ablation encoding initialises and gives both losses."""
    cfg = dataclasses.replace(CFG, gripper_encoding=encoding)
    p = jax.eval_shape(lambda k: init_params(cfg, k, 1.0, 1.0), jax.random.key(0))
    batch = make_batch(0)
    total, parts = jax.eval_shape(lambda p, b, k: generator_loss(p, cfg, b, k), p, batch, jax.random.key(0))
    loss, metrics = jax.eval_shape(lambda p, b: discriminator_loss(p, cfg, b), p, batch)
    assert total.shape == () and loss.shape == () and set(parts) == {"translation", "rotation"}
    assert set(metrics) == {"bce", "accuracy", "true_positive_rate", "true_negative_rate"}


# --------------------------------------------------------------------------------------- modules


def test_split_dense_equals_dense_of_concatenation():
    widths = (3, 5, 2)
    parts = [np.random.default_rng(i).normal(size=(4, w)).astype(np.float32) for i, w in enumerate(widths)]
    mod = _SplitDense(widths, 7)
    v = mod.init(jax.random.key(1), 0, parts[0], method=_SplitDense.part)
    v = jax.tree.map(lambda x: x + 0.1, v)  # a non-zero bias
    split = sum(mod.apply(v, i, x, method=_SplitDense.part) for i, x in enumerate(parts))
    split = split + mod.apply(v, method=_SplitDense.bias)
    dense = jnp.concatenate(parts, -1) @ v["params"]["kernel"] + v["params"]["bias"]
    np.testing.assert_allclose(split, dense, rtol=1e-5, atol=1e-6)


def test_networks_per_grasp_and_per_object(params, fns):
    batch = make_batch(1)
    pts = jnp.asarray(batch["points"]) * KAPPA_GEN
    x = se3.pose_to_vector(jnp.asarray(batch["grasps"]), KAPPA_GEN)
    t = jnp.asarray(np.random.default_rng(2).integers(0, 20, (B, G)), jnp.int32)
    desc, fam = batch["descriptor"], batch["family"]

    def eps_of(pts=pts, desc=desc, x=x, t=t):
        return np.asarray(fns["denoiser"](params["generator"], pts, desc, fam, x, t))

    def logit_of(pts=batch["points"], desc=desc, grasps=batch["grasps"]):
        return np.asarray(fns["score"](params, pts, desc, fam, grasps))

    eps, logit = eps_of(), logit_of()
    assert eps.shape == (B, G, 6) and eps.dtype == np.float32 and np.isfinite(eps).all()
    assert logit.shape == (B, G) and logit.dtype == np.float32 and np.isfinite(logit).all()
    # Each grasp's output depends on that grasp alone: permuting the grasps permutes the outputs.
    perm = np.random.default_rng(3).permutation(G)
    np.testing.assert_allclose(eps_of(x=x[:, perm], t=t[:, perm]), eps[:, perm], atol=1e-5)
    np.testing.assert_allclose(logit_of(grasps=batch["grasps"][:, perm]), logit[:, perm], atol=1e-5)
    # Objects do not talk to each other (no batch statistics): changing object 1 leaves object 0.
    for new, old in ((eps_of(pts=pts.at[1].multiply(1.7)), eps),
                     (logit_of(pts=batch["points"] * np.float32([[[1]], [[1.7]]])), logit)):
        np.testing.assert_allclose(new[0], old[0], atol=1e-6)
        assert np.abs(new[1] - old[1]).max() > 1e-3
    # The timestep and the gripper reach the outputs.
    assert np.abs(eps_of(t=(t + 5) % 20) - eps).max() > 1e-3
    assert np.abs(eps_of(desc=desc[::-1]) - eps).max() > 1e-3
    assert np.abs(logit_of(desc=desc[::-1]) - logit).max() > 1e-3


# ---------------------------------------------------------------------------------- generate/score


def test_generate_rigid_and_in_callers_frame(params, fns):
    batch = make_batch(4)
    pts = batch["points"] + np.float32([[[0.3, -1.2, 0.7]], [[-2.0, 0.5, 0.1]]])
    key = jax.random.key(5)

    def sample(pts, key):
        return np.asarray(fns["generate"](params, pts, batch["descriptor"], batch["family"], key, NUM_SAMPLES))

    out = sample(pts, key)
    assert out.shape == (B, NUM_SAMPLES, 4, 4) and out.dtype == np.float32 and np.isfinite(out).all()
    R = out[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    np.testing.assert_array_equal(out[..., 3, :], np.broadcast_to([0, 0, 0, 1], out.shape[:-1]))
    # The x0 clamp keeps each translation within 1 / kappa of the cloud mean, in the caller's frame.
    offset = np.abs(out[..., :3, 3] - pts.mean(axis=1)[:, None])
    assert (offset <= 1 / KAPPA_GEN + 1e-5).all() and offset.max() > 0.05
    # Moving the cloud moves the grasps by the same vector (same key), rotations unchanged.
    v = np.float32([0.5, 0.25, -1.0])
    moved = sample(pts + v, key)
    np.testing.assert_allclose(moved[..., :3, 3], out[..., :3, 3] + v, atol=1e-5)
    np.testing.assert_allclose(moved[..., :3, :3], R, atol=1e-5)
    # Grasps of one object differ, and another key gives other samples.
    assert np.abs(out[:, 0] - out[:, 1]).max() > 1e-3
    assert np.abs(sample(pts, jax.random.key(6)) - out).max() > 1e-3


def test_score_invariant_to_translating_cloud_and_grasps(params, fns):
    batch = make_batch(7)
    args = (batch["descriptor"], batch["family"])
    logits = np.asarray(fns["score"](params, batch["points"], *args, batch["grasps"]))
    v = np.float32([1.5, -0.7, 2.0])
    moved = batch["grasps"].copy()
    moved[..., :3, 3] += v
    np.testing.assert_allclose(fns["score"](params, batch["points"] + v, *args, moved), logits, atol=1e-4)
    # Moving the grasps alone is a different question.
    assert np.abs(np.asarray(fns["score"](params, batch["points"], *args, moved)) - logits).max() > 1e-3
    with pytest.raises(ValueError, match="grasps"):
        score(params, CFG, batch["points"], *args, batch["grasps"][:, :, :3])


def test_grasp_occupancy_counts_points_in_the_hands_grid_and_moves_with_it():
    """Hand-computed cells of a 2^3 grid over a Franka-like open box (8 x 1.8 x 1.8 cm at z = 10
    cm); the same counts when cloud and grasp move together; a point outside is not counted; and
    the branch changes the discriminator's parameter tree only by its own layers."""
    desc = jnp.asarray(FRANKA[None])
    pts = jnp.float32([[[0.02, 0.004, 0.105], [-0.02, 0.004, 0.105], [-0.02, -0.004, 0.095], [0.0, 0.0, 0.16]]])
    grasp = jnp.eye(4)[None, None]
    counts = np.expm1(np.asarray(grasp_occupancy(pts, grasp, desc, 2, 1.0)))[0, 0]
    # cells (x, y, z) in x-major order: (1, 1, 1) = 7, (0, 1, 1) = 3, (0, 0, 0) = 0
    np.testing.assert_allclose(counts, [1, 0, 0, 1, 0, 0, 0, 1], atol=1e-6)
    # beside a grasp that sees none of the cloud, in a batch of two clouds: no count leaks between
    # grasps or clouds (the points outside a grid are skipped, not parked in a cell)
    away = jnp.eye(4).at[:3, 3].set(jnp.float32([1.0, 0.0, 0.0]))
    grasps = jnp.stack([jnp.stack([away, jnp.eye(4)]), jnp.stack([jnp.eye(4), away])])
    both = np.expm1(np.asarray(grasp_occupancy(jnp.concatenate([pts, pts]), grasps, jnp.concatenate([desc, desc]),
                                               2, 1.0)))
    np.testing.assert_allclose(both[[0, 1], [1, 0]], [counts, counts], atol=1e-6)
    np.testing.assert_allclose(both[[0, 1], [0, 1]], 0.0, atol=1e-6)
    rot = np.asarray(se3.random_rotation(jax.random.key(3), ()))
    pose = np.eye(4, dtype=np.float32)
    pose[:3, :3], pose[:3, 3] = rot, [0.3, -0.2, 0.1]
    moved = grasp_occupancy(pts @ rot.T + pose[:3, 3], jnp.asarray(pose)[None, None], desc, 2, 1.0)
    np.testing.assert_allclose(np.expm1(np.asarray(moved))[0, 0], counts, atol=1e-5)
    # a wider grid takes the far point too (extent 8: 7.2 cm half height about the box centre)
    assert float(np.expm1(np.asarray(grasp_occupancy(pts, grasp, desc, 2, 8.0))).sum()) == pytest.approx(4)
    local = dataclasses.replace(CFG, disc_local_bins=4)
    shapes = jax.eval_shape(lambda: init_params(local, jax.random.key(0), 1.0, 1.0))["discriminator"]["params"]
    plain = jax.eval_shape(lambda: init_params(CFG, jax.random.key(0), 1.0, 1.0))["discriminator"]["params"]
    assert set(shapes) - set(plain) == {"local_hidden", "local_out"}
    assert shapes["local_hidden"]["kernel"].shape == (64, local.disc_local_dim)
    with pytest.raises(ValueError, match="disc_local_bins"):
        ModelConfig(disc_local_bins=-1)


def test_box_frame_makes_an_off_centre_box_the_centred_one(params, fns):
    """recentre_gripper (on in the presets): a gripper whose open box sits at o = (cx, cy) off its
    base axis gets the grasps of the same box centred, moved back by -R o, and the same scores."""
    assert CFG.recentre_gripper
    off, centred = FRANKA.copy(), FRANKA.copy()
    off[3:5], off[9:11] = (-0.047, 0.015), (-0.045, 0.015)  # the Fourier hand's box centres
    centred[3:5], centred[9:11] = 0.0, (0.002, 0.0)
    batch = make_batch(9)
    fam, key = batch["family"], jax.random.key(3)
    d_off, d_centred = np.stack([off, WIDE]), np.stack([centred, WIDE])
    a = np.asarray(fns["generate"](params, batch["points"], d_off, fam, key, NUM_SAMPLES))
    b = np.asarray(fns["generate"](params, batch["points"], d_centred, fam, key, NUM_SAMPLES))
    o = np.float32([-0.047, 0.015, 0.0])
    np.testing.assert_allclose(a[0, :, :3, :3], b[0, :, :3, :3], atol=1e-6)
    np.testing.assert_allclose(a[0, :, :3, 3], b[0, :, :3, 3] - b[0, :, :3, :3] @ o, atol=1e-5)
    np.testing.assert_allclose(a[1], b[1], atol=1e-6)  # WIDE's box is centred: nothing moves
    # scores: the off-centre gripper's grasp is the centred gripper's grasp moved by +R o
    grasps = batch["grasps"]
    moved = grasps.copy()
    moved[0, :, :3, 3] += grasps[0, :, :3, :3] @ o
    np.testing.assert_allclose(fns["score"](params, batch["points"], d_off, fam, grasps),
                               fns["score"](params, batch["points"], d_centred, fam, moved), atol=1e-5)
    # without the box frame the networks see the offset itself
    plain = dataclasses.replace(CFG, recentre_gripper=False)
    c = np.asarray(jit(generate, static_argnames=("cfg", "num_grasps"))(
        params, plain, batch["points"], d_off, fam, key, NUM_SAMPLES))
    assert np.abs(c[0, :, :3, 3] - a[0, :, :3, 3]).max() > 1e-3


def test_max_box_depth_presents_a_deeper_hand_as_one_at_that_depth(params, fns):
    """max_box_depth (a trained model's deepest training box): a hand whose box lies deeper gets the
    grasps of the same hand with its base moved forward to that depth, moved back along their
    approach axes, and the same scores; a hand not deeper (FRANKA) is untouched."""
    deep = dataclasses.replace(CFG, max_box_depth=0.12)
    wide_far = WIDE.copy()
    wide_far[[5, 11]] += 0.05  # the same hand with its base 5 cm further back: both beyond 0.12
    batch = make_batch(9)
    fam, key, pts = batch["family"], jax.random.key(3), batch["points"]
    gen = jit(generate, static_argnames=("cfg", "num_grasps"))
    near = np.asarray(gen(params, deep, pts, np.stack([FRANKA, WIDE]), fam, key, NUM_SAMPLES))
    far = np.asarray(gen(params, deep, pts, np.stack([FRANKA, wide_far]), fam, key, NUM_SAMPLES))
    back = np.float32([0.0, 0.0, 0.05])
    np.testing.assert_allclose(far[1, :, :3, :3], near[1, :, :3, :3], atol=1e-6)
    np.testing.assert_allclose(far[1, :, :3, 3], near[1, :, :3, 3] - near[1, :, :3, :3] @ back, atol=1e-5)
    # a hand not deeper is not moved: FRANKA's grasps are the model's without the limit
    plain = np.asarray(fns["generate"](params, pts, np.stack([FRANKA, WIDE]), fam, key, NUM_SAMPLES))
    np.testing.assert_allclose(near[0], plain[0], atol=1e-6)
    assert np.abs(near[1, :, :3, 3] - plain[1, :, :3, 3]).max() > 1e-3  # WIDE (0.16) is deeper
    grasps = batch["grasps"]
    forward = grasps.copy()
    forward[1, :, :3, 3] += grasps[1, :, :3, :3] @ back  # the far hand's grasp, as the near hand's
    sc = jit(score, static_argnames=("cfg",))
    np.testing.assert_allclose(sc(params, deep, pts, np.stack([FRANKA, wide_far]), fam, grasps),
                               sc(params, deep, pts, np.stack([FRANKA, WIDE]), fam, forward), atol=1e-5)
    # without the limit the networks see the deeper box itself
    seen = np.abs(np.asarray(fns["score"](params, pts, np.stack([FRANKA, wide_far]), fam, grasps))
                  - np.asarray(fns["score"](params, pts, np.stack([FRANKA, WIDE]), fam, forward)))
    assert seen[1].max() > 1e-4
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="max_box_depth"):
            ModelConfig(max_box_depth=bad)


def test_shared_fps_centres_change_nothing(params, fns):
    """`gxjax.sample` runs FPS once for both encoders: the generator's samples are bit for bit its
    own, and so are the discriminator's logits when the two kappas are equal (as trained)."""
    batch = make_batch(8)
    args = (batch["descriptor"], batch["family"])
    same = {**params, "kappa_disc": params["kappa_gen"]}
    key = jax.random.key(3)

    @jit
    def shared(p, pts, descriptor, family, grasps, key):
        centres = shared_centres(p, CFG, pts)
        return (generate(p, CFG, pts, descriptor, family, key, NUM_SAMPLES, centres),
                score(p, CFG, pts, descriptor, family, grasps, centres))

    gen, logits = shared(same, batch["points"], *args, batch["grasps"], key)
    np.testing.assert_array_equal(gen, fns["generate"](same, batch["points"], *args, key, NUM_SAMPLES))
    np.testing.assert_array_equal(logits, fns["score"](same, batch["points"], *args, batch["grasps"]))
    other = dataclasses.replace(CFG, disc_pointnet=dataclasses.replace(CFG.disc_pointnet, num_centroids=(16, 8)))
    assert shared_centres(same, other, batch["points"]) is None  # counts differ: each encoder its own


# ---------------------------------------------------------------------------------------- losses


def test_hard_mining_matches_numpy(params, fns):
    batch = make_batch(8)
    _, _, loss, metrics, _ = fns["discriminator"](params, OPT.init(params["discriminator"]), batch,
                                                  jax.random.key(0))
    x = np.asarray(fns["score"](params, batch["points"], batch["descriptor"], batch["family"],
                                batch["grasps"]), np.float64)
    y = batch["labels"].astype(np.float64)
    prob = 1 / (1 + np.exp(-x))
    bce = -(y * np.log(prob) + (1 - y) * np.log(1 - prob))
    k = int(0.75 * B * G)
    assert k == 10
    top = np.sort(bce.ravel())[::-1][:k]
    np.testing.assert_allclose(loss, top.mean(), rtol=1e-4)
    assert abs(top.mean() - bce.mean()) > 1e-3  # mining is not the plain mean here
    np.testing.assert_allclose(metrics["bce"], bce.mean(), rtol=1e-4)
    pred, pos = x > 0, y > 0.5
    np.testing.assert_allclose(metrics["accuracy"], np.mean(pred == pos), atol=1e-6)
    np.testing.assert_allclose(metrics["true_positive_rate"], (pred & pos).sum() / pos.sum(), atol=1e-6)
    np.testing.assert_allclose(metrics["true_negative_rate"], (~pred & ~pos).sum() / (~pos).sum(), atol=1e-6)


@pytest.mark.parametrize("net", ["generator", "discriminator"])
def test_losses_decrease_when_overfitting_and_gradients_stay_in_their_network(params, fns, net):
    """50 AdamW steps on one fixed batch, fresh diffusion draws each step; the loss is compared at one
    fixed key (the same timesteps and noise) before and after. 50, not 30: the discriminator sits
    near ln 2 for about 25 steps before it starts to separate the classes."""
    batch, step = make_batch(11), fns[net]
    other = "discriminator" if net == "generator" else "generator"
    p, state = params, OPT.init(params[net])
    eval_key = jax.random.key(99)
    _, _, before, aux, grads = step(p, state, batch, eval_key)
    # Gradients reach this network alone: none into the other one or into kappa (stop_gradient).
    assert not any(np.any(np.asarray(g)) for g in jax.tree.leaves(grads[other]))
    assert float(grads["kappa_gen"]) == 0.0 and float(grads["kappa_disc"]) == 0.0
    own = [np.asarray(g) for g in jax.tree.leaves(grads[net])]
    assert all(np.isfinite(g).all() for g in own) and sum(np.abs(g).sum() for g in own) > 0
    losses = []
    for i in range(50):
        p, state, loss, aux, _ = step(p, state, batch, jax.random.fold_in(jax.random.key(12), i))
        losses.append(float(loss))
    after = float(step(p, state, batch, eval_key)[2])
    assert np.isfinite(losses).all() and all(np.isfinite(np.asarray(a)) for a in jax.tree.leaves(aux))
    unchanged = jax.tree.map(lambda a, b: np.array_equal(a, b), p[other], params[other])
    assert all(jax.tree.leaves(unchanged)) and float(p["kappa_gen"]) == KAPPA_GEN
    print(f"\n{net}: loss {float(before):.4f} -> {after:.4f} after 50 AdamW steps")
    assert after < (0.85 if net == "generator" else 0.5) * float(before), (float(before), after)


# ------------------------------------------------------------------------------------- no retrace


def test_jitted_functions_do_not_retrace(params, fns):
    traces = fns["traces"]
    outs = []
    for seed in (20, 21):
        batch = make_batch(seed)
        outs.append((
            fns["generate"](params, batch["points"], batch["descriptor"], batch["family"],
                            jax.random.key(0), NUM_SAMPLES),
            fns["generator"](params, OPT.init(params["generator"]), batch, jax.random.key(1))[2],
            fns["discriminator"](params, OPT.init(params["discriminator"]), batch, jax.random.key(1))[2],
        ))
    # Every call of the module, this test's two included, used one trace per program.
    for name, sig in {"generate": ((B, P, 3), NUM_SAMPLES), "generator": (B, G, 4, 4),
                      "discriminator": (B, G, 4, 4)}.items():
        assert traces[name] == [sig], (name, traces[name])
    for x, y in zip(outs[0], outs[1], strict=True):
        assert np.abs(np.asarray(x) - np.asarray(y)).max() > 1e-6
