"""mjx_biped: a massively vectorised MJX biped trainer for guided curriculum learning.

    import jax, mjx_biped
    env = mjx_biped.make_env("stairs")
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, jax.numpy.zeros(env.action_size))
"""

from mjx_biped.config import EnvConfig, TrainConfig
from mjx_biped.env import BipedEnv, check_config, make_env
from mjx_biped.evaluation import load_policy
from mjx_biped.terrain import TERRAINS

__all__ = ["BipedEnv", "EnvConfig", "TERRAINS", "TrainConfig", "check_config", "load_policy",
           "make_env"]
