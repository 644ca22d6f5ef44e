"""gxjax: the SE(3) diffusion grasp generator and discriminator (pure JAX/Flax).

The model code lands with issue 4 and `gxjax.sample()` with issue 5; this package never imports
mujoco, so sampling grasps needs only JAX and numpy.
"""
