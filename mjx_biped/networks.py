"""Policy and value networks for Brax PPO: an MLP on obs["state"], a CNN beside it for pixels.

The observation is a dict. `obs["state"]` (the 51-number robot state) goes through Brax's
running mean/std normaliser and an MLP. Keys starting with "pixels/" (the depth image, added
by a later issue) are not normalised: when any is present, each goes through a small CNN
(Brax's `VisionMLP`, laid out by `ppo.cnn`) whose features are concatenated with the
normalised state before the MLP. With no pixel keys the networks are exactly Brax's
`make_ppo_networks` on "state".

An asymmetric critic (`env.critic_levels`): when the observation has a "privileged_state"
key (the state with the curriculum levels appended), the value network reads it in place
of "state"; the policy never does. Its state part is normalised as "state" is, its last
`len(curriculum.LEVEL_FEATURES)` numbers (already of order one) are passed through raw.

`network_factory(ppo_cfg)` gives the `network_factory` argument of `ppo.train`; the same
factory rebuilds the networks from a checkpoint's observation shapes (`load_policy`).

Mixed precision (`ppo.network_dtype=bfloat16`): the parameters, the optimiser and the
normaliser stay float32; inside each forward pass the parameters, the normalised state and
the pixels are cast to the compute dtype, so every matmul and convolution runs in it, and the
output is cast back to float32 for the action distribution and PPO's loss. Gradients reach
the float32 parameters through the casts.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
from brax.training import distribution, types
from brax.training import networks as brax_networks
from brax.training.agents.ppo import networks as ppo_networks

from mjx_biped.config import CNNConfig, PPOConfig
from mjx_biped.curriculum import LEVEL_FEATURES

STATE_KEY = "state"
PRIVILEGED_KEY = "privileged_state"  # env.OBS_PRIVILEGED: the critic's state
PIXEL_PREFIX = "pixels/"

# How the CNN's last feature map becomes the MLP's input (ppo.cnn.pool; Brax's names).
CNN_POOLS = ("avg", "max", "spatial_softmax", "none")

# Compute dtypes the networks may run in (ppo.network_dtype); parameters stay float32.
NETWORK_DTYPES = ("float32", "bfloat16")


def pixel_keys(observation_size: Mapping[str, Any]) -> tuple[str, ...]:
    """Observation keys that hold images (not normalised, read by the CNN)."""
    return tuple(sorted(k for k in observation_size if k.startswith(PIXEL_PREFIX)))


def activation_fn(name: str) -> Callable:
    """A Brax-registered activation by name (so checkpoints can name it)."""
    if name not in brax_networks.ACTIVATION:
        raise ValueError(f"unknown activation {name!r}; valid: "
                         f"{', '.join(sorted(brax_networks.ACTIVATION))}")
    return brax_networks.ACTIVATION[name]


def compute_dtype(name: str) -> jnp.dtype:
    """A network compute dtype by name (ppo.network_dtype)."""
    if name not in NETWORK_DTYPES:
        raise ValueError(f"unknown network dtype {name!r}; valid: {', '.join(NETWORK_DTYPES)}")
    return jnp.dtype(name)


def check_action_std_scale(scale: float) -> float:
    """ppo.action_std_scale must be a finite number > 0."""
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"action_std_scale must be a finite number > 0 (1 = Brax's std), "
                         f"got {scale}")
    return scale


def check_obs_clip(clip: float) -> float:
    if not (clip >= 0 and math.isfinite(clip)):
        raise ValueError(f"must be >= 0 (0 = off), got {clip}")
    return clip


def check_cnn(cnn: CNNConfig) -> CNNConfig:
    """ppo.cnn: equally long, non-empty lists of positive integers and a known pool (the
    messages name the ppo.cnn keys)."""
    lists = {"channels": cnn.channels, "kernels": cnn.kernels, "strides": cnn.strides}
    for name, values in lists.items():
        if not values or not all(isinstance(v, int) and v > 0 for v in values):
            raise ValueError(f"ppo.cnn.{name} must be a non-empty list of positive integers "
                             f"(one per convolution), got {values!r}")
    if len({len(v) for v in lists.values()}) > 1:
        raise ValueError("ppo.cnn.channels, ppo.cnn.kernels and ppo.cnn.strides need one "
                         f"entry per convolution each, got {len(cnn.channels)}, {len(cnn.kernels)} "
                         f"and {len(cnn.strides)}")
    if cnn.pool not in CNN_POOLS:
        raise ValueError(f"unknown ppo.cnn.pool {cnn.pool!r}; valid: {', '.join(CNN_POOLS)}")
    return cnn


def _raw_tail(preprocess: types.PreprocessObservationFn, n_raw: int
              ) -> types.PreprocessObservationFn:
    """`preprocess` (the normaliser) for all but the last `n_raw` numbers, which pass raw.

    For the critic's levels: guide f is 1 in every env through stage 1, so a running std
    learnt from it is near 0 and its first cut would reach the MLP as tens of stds.
    """

    def apply(obs: jax.Array, processor_params: Any) -> jax.Array:
        normalised = preprocess(obs, processor_params)
        return jnp.concatenate(
            [normalised[..., :-n_raw], obs[..., -n_raw:].astype(normalised.dtype)], axis=-1)

    return apply


def value_obs_key(observation_size: Mapping[str, Any]) -> str:
    """The key the value network reads: the privileged state when the env gives one."""
    return PRIVILEGED_KEY if PRIVILEGED_KEY in observation_size else STATE_KEY


def _cast_floats(tree: Any, dtype: jnp.dtype) -> Any:
    return jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


def _in_dtype(net: brax_networks.FeedForwardNetwork, dtype: jnp.dtype
              ) -> brax_networks.FeedForwardNetwork:
    """`net` computing in `dtype`: float32 parameters cast on the way in, output back out."""

    def apply(processor_params: Any, params: Any, obs: Mapping[str, jax.Array]) -> jax.Array:
        # The state is normalised in float32 by the preprocessor (cast after it); the
        # pixels skip the normaliser, so they are cast here.
        obs = {k: (v.astype(dtype) if k.startswith(PIXEL_PREFIX) else v) for k, v in obs.items()}
        out = net.apply(processor_params, _cast_floats(params, dtype), obs)
        return out.astype(jnp.float32)

    return brax_networks.FeedForwardNetwork(init=net.init, apply=apply)


def make_networks(
    observation_size: types.ObservationSize,
    action_size: int,
    preprocess_observations_fn: types.PreprocessObservationFn = (
        types.identity_observation_preprocessor),
    policy_hidden: Sequence[int] = (256, 256, 128),
    value_hidden: Sequence[int] = (256, 256, 128),
    activation: str = "swish",
    dtype: str = "float32",
    action_std_scale: float = 1.0,
    cnn: CNNConfig = CNNConfig(),
    obs_clip: float = 0.0,
) -> ppo_networks.PPONetworks:
    """PPO policy (tanh-Gaussian) and value networks for a dict observation.

    `obs_clip` > 0 clips what `preprocess_observations_fn` returns (the normalised state)
    to +-obs_clip.
    """
    if not isinstance(observation_size, Mapping) or STATE_KEY not in observation_size:
        raise ValueError(f"the observation must be a dict with a {STATE_KEY!r} key, "
                         f"got {observation_size!r}")
    act = activation_fn(activation)
    compute = compute_dtype(dtype)
    check_action_std_scale(action_std_scale)
    check_obs_clip(obs_clip)
    check_cnn(cnn)
    if obs_clip > 0:
        unclipped = preprocess_observations_fn

        def preprocess_observations_fn(obs: Any, processor_params: Any) -> Any:
            return jax.tree_util.tree_map(lambda x: jnp.clip(x, -obs_clip, obs_clip),
                                          unclipped(obs, processor_params))
    if compute == jnp.float32:
        return _make_float32_networks(observation_size, action_size, preprocess_observations_fn,
                                      policy_hidden, value_hidden, act, action_std_scale, cnn)
    normalise = preprocess_observations_fn

    def preprocess(obs: jax.Array, processor_params: Any) -> jax.Array:
        return normalise(obs, processor_params).astype(compute)

    nets = _make_float32_networks(observation_size, action_size, preprocess, policy_hidden,
                                  value_hidden, act, action_std_scale, cnn)
    return ppo_networks.PPONetworks(
        policy_network=_in_dtype(nets.policy_network, compute),
        value_network=_in_dtype(nets.value_network, compute),
        parametric_action_distribution=nets.parametric_action_distribution)


def _make_float32_networks(
    observation_size: Mapping[str, Any],
    action_size: int,
    preprocess_observations_fn: types.PreprocessObservationFn,
    policy_hidden: Sequence[int],
    value_hidden: Sequence[int],
    act: Callable,
    action_std_scale: float,
    cnn: CNNConfig,
) -> ppo_networks.PPONetworks:
    """Brax's MLP (state only) or vision (CNN on pixels + MLP) PPO networks."""
    pixels = pixel_keys(observation_size)
    value_key = value_obs_key(observation_size)
    value_preprocess = preprocess_observations_fn
    if value_key == PRIVILEGED_KEY:
        value_preprocess = _raw_tail(preprocess_observations_fn, len(LEVEL_FEATURES))
    # Brax's tanh-Gaussian with its std (softplus of the policy's output + 0.001) multiplied
    # by action_std_scale: the policy's output layout (loc, scale) is the same for any scale.
    dist = distribution.NormalTanhDistribution(event_size=action_size,
                                               var_scale=action_std_scale)
    if not pixels:
        nets = ppo_networks.make_ppo_networks(
            observation_size, action_size,
            preprocess_observations_fn=preprocess_observations_fn,
            policy_hidden_layer_sizes=tuple(policy_hidden),
            value_hidden_layer_sizes=tuple(value_hidden),
            activation=act,
            policy_obs_key=STATE_KEY,
            value_obs_key=STATE_KEY,
        )
        value = nets.value_network
        if value_key != STATE_KEY:  # as make_ppo_networks builds it, on the other key
            value = brax_networks.make_value_network(
                observation_size, preprocess_observations_fn=value_preprocess,
                hidden_layer_sizes=tuple(value_hidden), activation=act, obs_key=value_key,
                kernel_init=jax.nn.initializers.lecun_uniform())
        return ppo_networks.PPONetworks(policy_network=nets.policy_network,
                                        value_network=value,
                                        parametric_action_distribution=dist)
    # The CNN slot: Brax's vision networks normalise only `state_obs_key` and feed every
    # "pixels/" key through its own CNN; other non-pixel keys are ignored.
    cnn = dict(cnn_output_channels=tuple(cnn.channels), cnn_kernel_size=tuple(cnn.kernels),
               cnn_stride=tuple(cnn.strides), cnn_global_pool=cnn.pool)
    size = {k: tuple(observation_size[k]) for k in dict.fromkeys((STATE_KEY, value_key, *pixels))}
    policy = brax_networks.make_policy_network_vision(
        size, dist.param_size, preprocess_observations_fn=preprocess_observations_fn,
        hidden_layer_sizes=list(policy_hidden), activation=act, state_obs_key=STATE_KEY, **cnn)
    value = brax_networks.make_value_network_vision(
        size, preprocess_observations_fn=value_preprocess,
        hidden_layer_sizes=list(value_hidden), activation=act, state_obs_key=value_key, **cnn)
    return ppo_networks.PPONetworks(policy_network=policy, value_network=value,
                                    parametric_action_distribution=dist)


def network_factory(cfg: PPOConfig) -> Callable[..., ppo_networks.PPONetworks]:
    """The `network_factory` for `brax.training.agents.ppo.train`, sized by the config."""
    activation_fn(cfg.activation)  # fail early on a bad name
    compute_dtype(cfg.network_dtype)
    check_action_std_scale(cfg.action_std_scale)
    check_obs_clip(cfg.obs_clip)
    check_cnn(cfg.cnn)
    return functools.partial(make_networks, policy_hidden=tuple(cfg.policy_hidden),
                             value_hidden=tuple(cfg.value_hidden), activation=cfg.activation,
                             dtype=cfg.network_dtype, action_std_scale=cfg.action_std_scale,
                             cnn=cfg.cnn, obs_clip=cfg.obs_clip)
