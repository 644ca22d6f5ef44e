"""gxjax: the SE(3) diffusion grasp generator and discriminator (pure JAX/Flax).

This package never imports mujoco: sampling and training need JAX and numpy (reading the
labeller's shards goes through `mjx_label.read_shard`, which loads numpy only).

Public surface (metres, radians; grasps are 4x4 `T_frame_grasp`, the gripper base frame):
  ModelConfig, init_params, generate, score, generator_loss, discriminator_loss
                       the networks (PointNet++ object encoders, gripper MLP, DDPM denoiser,
                       discriminator) as pure functions over a params pytree that carries kappa
  DataConfig, GraspDataset
                       fixed-shape training batches from labeller shards (partial clouds,
                       augmentation, the discriminator's source mix), kappa from the data
  TrainConfig, TrainState, train, load_state
                       the resumable, data-parallel training run in a workdir
                       (`python -m experiments.train`)
  load, sample, sample_batch, Grasps, Model, save_model
                       grasps for a cloud and a gripper (Gripper or 12-d descriptor): diffusion
                       and bounding-box experts ranked by the discriminator, top-k, opening;
                       `load()` is the shipped default model, `save_model` exports one; the
                       object filter drops grasps whose open hand penetrates the cloud
  object_collision_free, top_k, spread_top_k
                       that filter, and `sample`'s top-k (the coverage rule by default; the
                       spread: kept grasps at least `min_separation` apart), alone, for grasps
                       from any source
  pose_to_vector, vector_to_pose
                       the 6-d diffusion vector [t * kappa, so(3) log / pi]
"""

from gxjax._src.data import DataConfig, GraspDataset
from gxjax._src.models import (
    ModelConfig,
    discriminator_loss,
    generate,
    generator_loss,
    init_params,
    score,
)
from gxjax._src.sample import (
    Grasps,
    Model,
    load,
    object_collision_free,
    sample,
    sample_batch,
    save_model,
    spread_top_k,
    top_k,
)
from gxjax._src.se3 import pose_to_vector, vector_to_pose
from gxjax._src.train import TrainConfig, TrainState, load_state, train

__all__ = [
    "DataConfig",
    "GraspDataset",
    "Grasps",
    "Model",
    "ModelConfig",
    "TrainConfig",
    "TrainState",
    "discriminator_loss",
    "generate",
    "generator_loss",
    "init_params",
    "load",
    "load_state",
    "object_collision_free",
    "pose_to_vector",
    "sample",
    "sample_batch",
    "save_model",
    "score",
    "spread_top_k",
    "top_k",
    "train",
    "vector_to_pose",
]
