"""The generator's denoiser and the discriminator, their losses, and the two inference calls.

Batches are objects x grasps: points (B, P, 3), one gripper per object (descriptor (B, 12), family
(B,)), and G grasps per object ((B, G, 6) pose vectors). The object and gripper embeddings are
computed once per object and broadcast over its G grasps.

Fusion. Both networks concatenate per-grasp embeddings with the per-object ones and feed the result
to an MLP (shared/REFERENCE.md; the official `attention="cat"` head). The first Dense of that MLP is
stored as one (D, D/2) kernel, exactly the concat Dense, but applied block by block: the object and
gripper blocks run once per object, the time block once per timestep value (t takes only T values,
so the whole time MLP runs on a (T, 512) table and is gathered), and only the pose block runs per
grasp. The output is the concatenation's; the full generator's per-grasp work drops from 5.0M to
1.3M multiply-adds, and sampling encodes the cloud once, not once per step. The released GraspGen-X
head ("cat_attn") adds three length-1 self-attention blocks before the MLP; the paper describes the
plain concatenation, which is what is built here.

Gripper frame (`ModelConfig.recentre_gripper`): both networks can work in the gripper's frame
moved along its own x and y to the centre of the fully-open box (the descriptor's entries 3:5),
with the descriptor's two box centres shifted to match; `generate` maps its grasps back to the
base frame and `score` maps the given ones in, so the API frames do not change. Every procedural
training gripper has its open box within 7 mm of the base's z axis, so a hand whose box sits off
it (the Fourier hand's thumb-against-fingers box: 4.7 cm in x) gets a descriptor no training
gripper had; moving the frame is exact for the box (it is the same box), and it leaves what the
networks see of such a hand inside the training range. The presets turn it on; the dataclass
default is off, so the configs of checkpoints trained before it (in the base frame) load as they
were trained.

Deepest box (`ModelConfig.max_box_depth`, a gxjax addition): the largest open-box centre depth (z)
among the hands a model trained on (training records it, `train` module docstring). A hand whose
box centre lies deeper, e.g. one whose base frame sits at the end of an adapter 0.2 m behind its
palm, is presented to both networks with its frame moved forward along its own z to that depth
(the descriptor's z entries shifted to match), and its grasps are moved back, as for the box frame;
any other hand is untouched. Exact for the hand (the same fingers, another base frame), and it keeps
the networks' gripper input inside what they learnt, and the generator's translations inside its
x0 clamp. Only the deep side: moving a hand shallower than every training hand back to the
shallowest cost 0.07-0.10 mAUC on the one such test hand, where deeper hands gained (BUILD_NOTES.md,
thirty-seventh session). Like the box frame it has no parameter; None (the default, and every model
recorded before it) turns it off.

Local view (`ModelConfig.disc_local_bins`, a gxjax addition): the paper's discriminator sees the
object only through one global PointNet++ embedding per object, the same for all its grasps, so
whether a given pose has a surface between its fingers, a corner, or nothing, must be read off that
embedding and six pose numbers. With the branch on, each grasp also gets the cloud as seen from its
own hand: the points counted in a bins^3 grid laid over the gripper's open box (from the descriptor,
scaled by `disc_local_extent` about its centre) in the grasp's frame, log(1 + count), embedded by a
two-layer MLP and added to the grasp's part of the head. It is a fixed-shape scatter (no
neighbour search), exact under any rigid motion of cloud and grasps together, and adds one part to
the head's first kernel, so checkpoints without it keep their parameter tree.

kappa lives in the parameter pytree (`params["kappa_gen"]`, `params["kappa_disc"]`, float32 scalars)
so checkpoints carry it, and enters every function through `stop_gradient`. Optimise one network's
subtree (`params["generator"]` or `params["discriminator"]`), never the whole dict: AdamW's decoupled
weight decay would shrink kappa and the other network even where their gradients are zero.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from gxjax._src import diffusion, encoders, se3
from gxjax._src.diffusion import DiffusionConfig
from gxjax._src.encoders import GRIPPER_ENCODINGS, GripperEncoder, PointNetConfig, PointNetPP


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Generator and discriminator architecture, diffusion and hard-mining settings.

    Hashable, so it can be a static argument of `jax.jit`. `full()` is the paper's network.

    Attributes:
      pointnet: the generator's object encoder.
      disc_pointnet: the discriminator's own object encoder.
      gripper_encoding: one of GRIPPER_ENCODINGS (the paper's ablations; "swept_volume" is the 12-d box).
      gripper_width: width of the gripper MLP and of its embedding.
      time_embed_dim: sinusoidal time embedding width and the time MLP's output width.
      time_hidden_dim: the time MLP's hidden width (Mish between the two layers).
      pose_embed_dim: the generator's pose embedding, 6 -> pose_embed_dim -> pose_embed_dim.
      disc_pose_embed_dim: the discriminator's pose embedding width E (official configs: 256).
      diffusion: DDPM settings; `diffusion.num_steps` is T.
      hard_fraction: the discriminator loss averages the largest `int(hard_fraction * B * G)` per-grasp
        BCE values of the batch.
      recentre_gripper: both networks work in the frame centred on the open box in x, y (module
        docstring); no parameter depends on it.
      disc_local_bins: bins per axis of the discriminator's grasp-frame occupancy grid
        (`grasp_occupancy`, module docstring "Local view"); 0 turns the branch off (the paper's
        discriminator, every checkpoint trained before it, and the ci preset); 8 in `small` and
        `full`.
      disc_local_extent: the grid's half size in half extents of the gripper's open box.
      disc_local_dim: width of the occupancy grid's embedding, bins^3 -> dim -> dim.
      max_box_depth: metres, the training hands' deepest open-box centre (module docstring,
        "Deepest box"), or None (off). No parameter depends on it; training fills it in from the
        data, never a preset.
    """

    pointnet: PointNetConfig = dataclasses.field(default_factory=PointNetConfig.full)
    disc_pointnet: PointNetConfig = dataclasses.field(default_factory=PointNetConfig.full)
    gripper_encoding: str = "swept_volume"
    gripper_width: int = 512
    time_embed_dim: int = 512
    time_hidden_dim: int = 2048
    pose_embed_dim: int = 512
    disc_pose_embed_dim: int = 256
    diffusion: DiffusionConfig = dataclasses.field(default_factory=DiffusionConfig)
    hard_fraction: float = 0.75
    recentre_gripper: bool = False
    disc_local_bins: int = 0
    disc_local_extent: float = 2.0
    disc_local_dim: int = 128
    max_box_depth: float | None = None

    def __post_init__(self):
        if self.gripper_encoding not in GRIPPER_ENCODINGS:
            raise ValueError(f"unknown gripper encoding {self.gripper_encoding!r}; choose from {GRIPPER_ENCODINGS}")
        if self.time_embed_dim < 4 or self.time_embed_dim % 2:
            raise ValueError(f"time_embed_dim must be even and >= 4, got {self.time_embed_dim}")
        for name in ("gripper_width", "time_hidden_dim", "pose_embed_dim", "disc_pose_embed_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0.0 < self.hard_fraction <= 1.0:
            raise ValueError(f"hard_fraction must be in (0, 1], got {self.hard_fraction}")
        if self.disc_local_bins < 0 or self.disc_local_bins > 16:
            raise ValueError(f"disc_local_bins must be in [0, 16] (0: off), got {self.disc_local_bins}")
        if self.max_box_depth is not None:
            if not (math.isfinite(float(self.max_box_depth)) and float(self.max_box_depth) > 0):
                raise ValueError(f"max_box_depth must be a positive finite depth in metres, got {self.max_box_depth}")
            object.__setattr__(self, "max_box_depth", float(self.max_box_depth))
        if not self.disc_local_extent > 0 or self.disc_local_dim < 1:
            raise ValueError(f"disc_local_extent must be > 0 and disc_local_dim >= 1, got "
                             f"{self.disc_local_extent}, {self.disc_local_dim}")

    @classmethod
    def ci(cls) -> ModelConfig:
        """Tiny (24K generator, 18K discriminator parameters), for CPU tests."""
        return cls(pointnet=PointNetConfig.ci(), disc_pointnet=PointNetConfig.ci(), gripper_width=32,
                   time_embed_dim=16, time_hidden_dim=32, pose_embed_dim=32, disc_pose_embed_dim=16,
                   recentre_gripper=True)

    @classmethod
    def small(cls) -> ModelConfig:
        """Half-width `full` (1.7M generator, 0.93M discriminator parameters, 0.74M without the local
        view), for short GPU runs."""
        return cls(pointnet=PointNetConfig.small(), disc_pointnet=PointNetConfig.small(), gripper_width=256,
                   time_embed_dim=256, time_hidden_dim=1024, pose_embed_dim=256, disc_pose_embed_dim=128,
                   recentre_gripper=True, disc_local_bins=8)

    @classmethod
    def full(cls) -> ModelConfig:
        """The paper's networks (REFERENCE.md "Generator", "Discriminator"), T = 20: 7.9M generator
        (object encoder 2.36M), 4.3M discriminator parameters (4.0M without the local view); in the
        box frame and with the discriminator's local view (gxjax additions)."""
        return cls(recentre_gripper=True, disc_local_bins=8)


# ---------------------------------------------------------------------------------------------
# Modules


class _SplitDense(nn.Module):
    """A Dense over the concatenation of parts of widths `widths`, applied one part at a time.

    `part(i, x)` is `x @ kernel[rows of part i]`; the Dense of the concatenation is the sum of the
    parts plus `bias()`. The parameters (kernel (sum(widths), features), bias) and their init are
    those of `nn.Dense` on the concatenation, so the split is invisible in a checkpoint.
    """

    widths: tuple[int, ...]
    features: int

    def setup(self):
        self.kernel = self.param("kernel", nn.initializers.lecun_normal(), (sum(self.widths), self.features))
        self.bias_ = self.param("bias", nn.initializers.zeros_init(), (self.features,))

    def part(self, i: int, x):
        start = sum(self.widths[:i])
        return x @ self.kernel[start:start + self.widths[i]]

    def bias(self):
        return self.bias_


def _sinusoid(t, dim: int):
    """Sinusoidal embedding of integer timesteps, (...) -> (..., dim): [sin(t f_i), cos(t f_i)],
    f_i = exp(-ln(1e4) i / (dim/2 - 1)), as the official `SinusoidalPosEmb`."""
    half = dim // 2
    freqs = jnp.exp(-math.log(10000.0) * jnp.arange(half) / (half - 1))
    arg = jnp.asarray(t, jnp.float32)[..., None] * freqs
    return jnp.concatenate([jnp.sin(arg), jnp.cos(arg)], axis=-1)


class Denoiser(nn.Module):
    """Epsilon prediction: (object cloud, gripper, x_t, t) -> eps.

    Time: sinusoid(512) -> Dense 2048 -> Mish -> Dense 512. Pose: Dense 512 -> ReLU -> Dense 512.
    Head on concat(pose, time, object, gripper) (D wide): Dense D/2 -> ReLU -> Dense D/4 -> ReLU ->
    Dense 6 (widths of `full`). `condition` holds the per-object and per-timestep work, `eps` the
    per-grasp work, so a sampler encodes once and runs only `eps` in its loop.
    """

    config: ModelConfig

    def setup(self):
        c = self.config
        self.object_encoder = PointNetPP(c.pointnet)
        self.gripper_encoder = GripperEncoder(c.gripper_encoding, c.gripper_width)
        self.time_hidden = nn.Dense(c.time_hidden_dim)
        self.time_out = nn.Dense(c.time_embed_dim)
        self.pose_hidden = nn.Dense(c.pose_embed_dim)
        self.pose_out = nn.Dense(c.pose_embed_dim)
        widths = (c.pose_embed_dim, c.time_embed_dim, c.pointnet.out_dim, c.gripper_width)
        d = sum(widths)
        self.head_in = _SplitDense(widths, d // 2)
        self.head_mid = nn.Dense(d // 4)
        self.head_out = nn.Dense(6)

    def condition(self, points, descriptor, family, centres=None):
        """points (B, P, 3) centred and kappa-scaled, descriptor (B, 12) metres, family (B,) int,
        centres: the encoder's FPS picks or None (`encoders.fps_centres`) ->
        {"object": (B, 1, D/2) object + gripper + bias terms, "time": (T, D/2) time terms}."""
        obj = self.object_encoder(points, None, centres)
        grip = self.gripper_encoder(descriptor, family)
        per_object = self.head_in.part(2, obj) + self.head_in.part(3, grip) + self.head_in.bias()
        steps = jnp.arange(self.config.diffusion.num_steps)
        time = self.time_out(jax.nn.mish(self.time_hidden(_sinusoid(steps, self.config.time_embed_dim))))
        return {"object": per_object[:, None], "time": self.head_in.part(1, time)}

    def eps(self, cond, x, t):
        """cond from `condition`, x (B, G, 6) noisy pose vectors, t (B, G) int in [0, T) -> (B, G, 6)."""
        pose = self.pose_out(nn.relu(self.pose_hidden(x)))
        h = nn.relu(self.head_in.part(0, pose) + cond["time"][t] + cond["object"])
        return self.head_out(nn.relu(self.head_mid(h)))

    def __call__(self, points, descriptor, family, x, t):
        return self.eps(self.condition(points, descriptor, family), x, t)


class Discriminator(nn.Module):
    """Grasp success logit: (object cloud, gripper, pose vector) -> logit.

    Its own object and gripper encoders; pose: Dense E -> ReLU -> Dense E; head on
    concat(pose, object, gripper) (D wide): Dense D/2 -> ReLU -> Dense D/4 -> ReLU -> Dense 1.
    """

    config: ModelConfig

    def setup(self):
        c = self.config
        self.object_encoder = PointNetPP(c.disc_pointnet)
        self.gripper_encoder = GripperEncoder(c.gripper_encoding, c.gripper_width)
        self.pose_hidden = nn.Dense(c.disc_pose_embed_dim)
        self.pose_out = nn.Dense(c.disc_pose_embed_dim)
        widths = (c.disc_pose_embed_dim, c.disc_pointnet.out_dim, c.gripper_width)
        if c.disc_local_bins:
            self.local_hidden = nn.Dense(c.disc_local_dim)
            self.local_out = nn.Dense(c.disc_local_dim)
            widths += (c.disc_local_dim,)
        d = sum(widths)
        self.head_in = _SplitDense(widths, d // 2)
        self.head_mid = nn.Dense(d // 4)
        self.head_out = nn.Dense(1)

    def __call__(self, points, descriptor, family, x, centres=None, local=None):
        """points (B, P, 3) centred and kappa-scaled, descriptor (B, 12), family (B,) int,
        x (B, G, 6) pose vectors, centres: the encoder's FPS picks or None, local: (B, G, bins^3)
        `grasp_occupancy` (with `disc_local_bins` only) -> (B, G) logits."""
        obj = self.object_encoder(points, None, centres)
        grip = self.gripper_encoder(descriptor, family)
        per_object = self.head_in.part(1, obj) + self.head_in.part(2, grip) + self.head_in.bias()
        pose = self.pose_out(nn.relu(self.pose_hidden(x)))
        per_grasp = self.head_in.part(0, pose)
        if self.config.disc_local_bins:
            per_grasp = per_grasp + self.head_in.part(3, self.local_out(nn.relu(self.local_hidden(local))))
        h = nn.relu(per_grasp + per_object[:, None])
        return self.head_out(nn.relu(self.head_mid(h)))[..., 0]


# ---------------------------------------------------------------------------------------------
# Pure functions


def _check_inputs(points, descriptor, family, grasps=None) -> tuple[int, int]:
    """Static shape checks at the API edge; returns (B, G) (G = 0 without grasps)."""
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, P, 3), got {points.shape}")
    b = points.shape[0]
    if descriptor.shape != (b, 12):
        raise ValueError(f"descriptor must be (B, 12) = {(b, 12)}, got {descriptor.shape}")
    if family.shape != (b,):
        raise ValueError(f"family must be (B,) = {(b,)}, got {family.shape}")
    if grasps is None:
        return b, 0
    if grasps.ndim != 4 or grasps.shape[0] != b or grasps.shape[2:] != (4, 4):
        raise ValueError(f"grasps must be (B, G, 4, 4) with B = {b}, got {grasps.shape}")
    return b, grasps.shape[1]


def _kappa(params, name: str):
    return jax.lax.stop_gradient(jnp.asarray(params[name], jnp.float32))


def _centred(points, kappa):
    """(mean (B, 3), the cloud centred on it and scaled by kappa (B, P, 3)): every network's input."""
    mean = jnp.mean(points, axis=1)
    return mean, (points - mean[:, None]) * kappa


def _box_frame(cfg: ModelConfig, descriptor, grasps=None, back: bool = False):
    """(descriptor, grasps) in the frame the networks work in (module docstring, "Gripper frame").

    descriptor (B, 12) metres; grasps (B, G, 4, 4) `T_caller_base` (or, with `back`, `T_caller_box`
    to be mapped back to the base) or None. The box frame is the base frame moved by
    o = (cx, cy, dz): cx, cy the open box's centre in x, y (with `cfg.recentre_gripper`), dz how far
    its centre's z lies beyond `cfg.max_box_depth` (0 when not): T_caller_box = T_caller_base @
    Trans(o), i.e. t + R o. Identity when both are off."""
    if not cfg.recentre_gripper and cfg.max_box_depth is None:
        return descriptor, grasps
    offset = jnp.zeros_like(descriptor[:, 3:6])  # (B, 3)
    if cfg.recentre_gripper:
        offset = offset.at[:, :2].set(descriptor[:, 3:5])
    if cfg.max_box_depth is not None:
        offset = offset.at[:, 2].set(jnp.maximum(descriptor[:, 5] - cfg.max_box_depth, 0.0))
    descriptor = descriptor.at[:, 3:6].add(-offset).at[:, 9:12].add(-offset)
    if grasps is not None:
        shift = jnp.einsum("bgij,bj->bgi", grasps[..., :3, :3], offset)
        grasps = grasps.at[..., :3, 3].add(-shift if back else shift)
    return descriptor, grasps


def _translate(poses, offset):
    """poses (B, G, 4, 4), offset (B, 3) -> poses moved by offset in the frame they are expressed in."""
    return poses.at[..., :3, 3].add(offset[:, None, :])


# half extents below this (a flat or degenerate box axis) are raised to it, so every grid cell has a size
_MIN_HALF_EXTENT = 0.005


def grasp_occupancy(points, grasps, descriptor, bins: int, extent: float):
    """The cloud as each grasp's hand sees it (module docstring, "Local view").

    Args:
      points: (B, P, 3) metres.
      grasps: (B, G, 4, 4) `T_frame_gripper` in the frame of `points`, in the networks' gripper
        frame (`_box_frame`'s output).
      descriptor: (B, 12) metres, in that gripper frame: entries 0:3 the open box's extents, 3:6
        its centre.
      bins: cells per axis; extent: the grid spans the open box scaled by this about its centre.

    Returns:
      (B, G, bins^3) float32, log(1 + points per cell), cells in x-major order; points outside the
      grid are not counted.
    """
    b, g = grasps.shape[:2]
    half = jnp.maximum(0.5 * descriptor[:, 0:3], _MIN_HALF_EXTENT) * extent  # (B, 3)
    rot, trans = grasps[..., :3, :3], grasps[..., :3, 3]
    # R^T (p - t) per grasp, as p R - t R (one (P, 3) x (3, 3) product per grasp)
    local = jnp.einsum("bpj,bgji->bgpi", points, rot) - jnp.einsum("bgj,bgji->bgi", trans, rot)[:, :, None]
    u = (local - descriptor[:, None, None, 3:6]) / half[:, None, None]
    cell = jnp.floor((u + 1.0) * (0.5 * bins)).astype(jnp.int32)  # (B, G, P, 3)
    inside = jnp.all((cell >= 0) & (cell < bins), axis=-1)
    cells = bins ** 3
    flat = (cell[..., 0] * bins + cell[..., 1]) * bins + cell[..., 2]
    ids = flat + cells * jnp.arange(b * g, dtype=jnp.int32).reshape(b, g, 1)
    # points outside the grid get an index past the end, which the scatter skips (most of a cloud
    # lies outside any one hand's box; no padding cell per grasp is needed to park them)
    ids = jnp.where(inside, ids, b * g * cells)
    counts = jnp.zeros(b * g * cells, jnp.float32).at[ids.reshape(-1)].add(1.0, mode="drop")
    return jnp.log1p(counts.reshape(b, g, cells))


def _local_view(cfg: ModelConfig, points, grasps, descriptor):
    """`grasp_occupancy` with the config's grid, or None when the branch is off."""
    if not cfg.disc_local_bins:
        return None
    return grasp_occupancy(points, grasps, descriptor, cfg.disc_local_bins, cfg.disc_local_extent)


def init_params(cfg: ModelConfig, key: jax.Array, kappa_gen: float, kappa_disc: float) -> dict:
    """Fresh parameters for both networks.

    Args:
      cfg: the model config.
      key: PRNG key (split between the two networks).
      kappa_gen, kappa_disc: translation scales, 1/m, Python floats (REFERENCE.md: 1 / mean extent
        of positive grasp translations; 1.0 turns scaling off).

    Returns:
      {"generator": Denoiser variables, "discriminator": Discriminator variables,
       "kappa_gen": () float32, "kappa_disc": () float32}: a plain pytree (orbax, `jax.sharding`).
    """
    for name, k in (("kappa_gen", kappa_gen), ("kappa_disc", kappa_disc)):
        if not (math.isfinite(float(k)) and float(k) > 0):
            raise ValueError(f"{name} must be a positive finite float, got {k}")
    return {**_init_networks(cfg, key), "kappa_gen": jnp.float32(kappa_gen), "kappa_disc": jnp.float32(kappa_disc)}


# Jitted: `init` runs the forward pass, and op by op that is about twice as slow on CPU as compiling it.
@functools.partial(jax.jit, static_argnums=0)
def _init_networks(cfg: ModelConfig, key: jax.Array) -> dict:
    k_gen, k_disc = jax.random.split(key)
    points = jnp.zeros((1, 8, 3), jnp.float32)  # parameter shapes do not depend on P or G
    descriptor = jnp.zeros((1, 12), jnp.float32)
    family = jnp.zeros((1,), jnp.int32)
    x = jnp.zeros((1, 1, 6), jnp.float32)
    t = jnp.zeros((1, 1), jnp.int32)
    return {
        "generator": Denoiser(cfg).init(k_gen, points, descriptor, family, x, t),
        "discriminator": Discriminator(cfg).init(
            k_disc, points, descriptor, family, x, None,
            jnp.zeros((1, 1, cfg.disc_local_bins ** 3), jnp.float32) if cfg.disc_local_bins else None),
    }


def generator_loss(params: dict, cfg: ModelConfig, batch: dict, key: jax.Array):
    """The official denoising loss on one batch (gradients reach `params["generator"]` only).

    Args:
      params: from `init_params`.
      cfg: the model config (static under jit).
      batch: "points" (B, P, 3) metres, centred on the cloud mean, not kappa-scaled; "grasps"
        (B, G, 4, 4) `T_cloud_grasp` in the same centred frame, metres; "descriptor" (B, 12) metres;
        "family" (B,) int index into GRIPPER_TYPES.
      key: PRNG key for the timesteps and the noise (one of each per grasp).

    Returns:
      (total, {"translation", "rotation"}) scalars: mean L2 norms of the noise error
      (`diffusion.loss`), total = their sum.
    """
    points, grasps = jnp.asarray(batch["points"]), jnp.asarray(batch["grasps"])
    descriptor, family = jnp.asarray(batch["descriptor"]), jnp.asarray(batch["family"], jnp.int32)
    b, g = _check_inputs(points, descriptor, family, grasps)
    descriptor, grasps = _box_frame(cfg, descriptor, grasps)
    kappa = _kappa(params, "kappa_gen")
    sched = diffusion.schedules(cfg.diffusion)
    k_t, k_noise = jax.random.split(key)
    t = jax.random.randint(k_t, (b, g), 0, cfg.diffusion.num_steps)
    noise = jax.random.normal(k_noise, (b, g, 6))
    x_t = diffusion.q_sample(sched, se3.pose_to_vector(grasps, kappa), t, noise)
    eps = Denoiser(cfg).apply(params["generator"], points * kappa, descriptor, family, x_t, t)
    return diffusion.loss(eps, noise)


def discriminator_loss(params: dict, cfg: ModelConfig, batch: dict):
    """BCE with hard-example mining (gradients reach `params["discriminator"]` only).

    Per-grasp BCE-with-logits, then the mean of the `k = max(1, int(cfg.hard_fraction * B * G))`
    largest values over the whole batch (the official `bce_topk`, k rounded down as there).

    Args:
      params: from `init_params`.
      cfg: the model config (static under jit).
      batch: as `generator_loss`, plus "labels" (B, G) float in [0, 1] (1 = success).

    Returns:
      (loss, metrics): loss a scalar; metrics "bce" (mean over all grasps, no mining), "accuracy"
      (logit > 0 vs label > 0.5), "true_positive_rate", "true_negative_rate" (0 where the batch has
      no grasp of that class).
    """
    points, grasps = jnp.asarray(batch["points"]), jnp.asarray(batch["grasps"])
    descriptor, family = jnp.asarray(batch["descriptor"]), jnp.asarray(batch["family"], jnp.int32)
    labels = jnp.asarray(batch["labels"], jnp.float32)
    b, g = _check_inputs(points, descriptor, family, grasps)
    if labels.shape != (b, g):
        raise ValueError(f"labels must be (B, G) = {(b, g)}, got {labels.shape}")
    descriptor, grasps = _box_frame(cfg, descriptor, grasps)
    kappa = _kappa(params, "kappa_disc")
    logits = Discriminator(cfg).apply(params["discriminator"], points * kappa, descriptor, family,
                                      se3.pose_to_vector(grasps, kappa), None,
                                      _local_view(cfg, points, grasps, descriptor))
    per_grasp = jnp.maximum(logits, 0.0) - logits * labels + jnp.log1p(jnp.exp(-jnp.abs(logits)))
    k = max(1, int(cfg.hard_fraction * b * g))
    loss = jnp.mean(jax.lax.top_k(per_grasp.reshape(-1), k)[0])
    pred, pos = logits > 0, labels > 0.5
    n_pos, n_neg = jnp.sum(pos), jnp.sum(~pos)
    metrics = {
        "bce": jnp.mean(per_grasp),
        "accuracy": jnp.mean(pred == pos),
        "true_positive_rate": jnp.sum(pred & pos) / jnp.maximum(n_pos, 1),
        "true_negative_rate": jnp.sum(~pred & ~pos) / jnp.maximum(n_neg, 1),
    }
    return loss, metrics


def generate(params: dict, cfg: ModelConfig, points, descriptor, family, key: jax.Array, num_grasps: int,
             centres=None):
    """Sample grasps with the whole DDPM reverse chain (one `lax.scan`, the cloud encoded once).

    Jit with `static_argnames=("cfg", "num_grasps")`.

    Args:
      params: from `init_params`.
      cfg: the model config.
      points: (B, P, 3) metres, in the caller's frame (centred on their mean here).
      descriptor: (B, 12) metres; family: (B,) int index into GRIPPER_TYPES.
      key: PRNG key.
      num_grasps: G, grasps per object (static).
      centres: `shared_centres(params, cfg, points)` or None (the encoder picks its own, the same).

    Returns:
      (B, G, 4, 4) float32 `T_caller_grasp`, metres. The x0 clamp of the sampler bounds every
      translation component to within 1 / kappa_gen of the cloud mean (in the box frame: the base
      then lies the box offset |o| further, `_box_frame`).
    """
    points = jnp.asarray(points, jnp.float32)
    descriptor, family = jnp.asarray(descriptor, jnp.float32), jnp.asarray(family, jnp.int32)
    b, _ = _check_inputs(points, descriptor, family)
    if num_grasps < 1:
        raise ValueError(f"num_grasps must be >= 1, got {num_grasps}")
    kappa = _kappa(params, "kappa_gen")
    mean, cloud = _centred(points, kappa)
    box_descriptor, _ = _box_frame(cfg, descriptor)
    model = Denoiser(cfg)
    cond = model.apply(params["generator"], cloud, box_descriptor, family, centres, method=Denoiser.condition)

    def denoise(x, t):
        return model.apply(params["generator"], cond, x, t, method=Denoiser.eps)

    x0 = diffusion.sample(denoise, diffusion.schedules(cfg.diffusion), key, (b, num_grasps, 6))
    return _box_frame(cfg, descriptor, _translate(se3.vector_to_pose(x0, kappa), mean), back=True)[1]


def score(params: dict, cfg: ModelConfig, points, descriptor, family, grasps, centres=None):
    """Discriminator logits for given grasps (sigmoid gives the success probability).

    Args:
      params: from `init_params`.
      cfg: the model config (static under jit).
      points: (B, P, 3) metres, in the caller's frame.
      descriptor: (B, 12) metres; family: (B,) int index into GRIPPER_TYPES.
      grasps: (B, G, 4, 4) `T_caller_grasp`, metres, same frame as `points`.
      centres: `shared_centres(params, cfg, points)` or None (the encoder's own FPS picks).

    Returns:
      (B, G) float32 logits; unchanged when points and grasps move together.
    """
    points, grasps = jnp.asarray(points, jnp.float32), jnp.asarray(grasps, jnp.float32)
    descriptor, family = jnp.asarray(descriptor, jnp.float32), jnp.asarray(family, jnp.int32)
    _check_inputs(points, descriptor, family, grasps)
    descriptor, grasps = _box_frame(cfg, descriptor, grasps)
    kappa = _kappa(params, "kappa_disc")
    mean, cloud = _centred(points, kappa)
    x = se3.pose_to_vector(_translate(grasps, -mean), kappa)
    return Discriminator(cfg).apply(params["discriminator"], cloud, descriptor, family, x, centres,
                                    _local_view(cfg, points, grasps, descriptor))


def shared_centres(params: dict, cfg: ModelConfig, points):
    """One set of FPS picks for both networks' encoders on `points` (B, P, 3) metres, or None when
    their centroid counts differ.

    They are the generator's own picks (on its centred, kappa_gen-scaled cloud), so `generate` gives
    exactly what it gives without them, and `score` too whenever kappa_disc equals kappa_gen (both
    come from the same training data); otherwise the discriminator's picks could differ from its own
    only where float rounding breaks a near-tie between two farthest points."""
    if cfg.pointnet.num_centroids != cfg.disc_pointnet.num_centroids:
        return None
    _, cloud = _centred(jnp.asarray(points, jnp.float32), _kappa(params, "kappa_gen"))
    return encoders.fps_centres(cloud, cfg.pointnet)
