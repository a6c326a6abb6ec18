"""``image_scale``: the image envs' views as SB3 images large enough for the ``Cnn*`` policies."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.envs.color_choice import ColorChoice
from sb3_memory.envs.meta_fetch import MetaFetch
from sb3_memory.testing import check_env_contract

# env class, the scale that makes it large enough for NatureCNN (36 x 36 pixels at least), its image axes
IMAGE_ENVS = {"ColorChoice": (ColorChoice, 8, (0, 1)), "MetaFetch": (MetaFetch, 12, (1, 2))}


@pytest.mark.parametrize("name", IMAGE_ENVS)
@pytest.mark.parametrize("scale", [1, 3])
def test_a_scaled_view_is_the_float_view_in_blocks_of_pixels(name: str, scale: int) -> None:
    env_class, _, (height, width) = IMAGE_ENVS[name]
    plain, scaled = env_class(), env_class(image_scale=scale)
    view, _ = plain.reset(seed=0)
    image, _ = scaled.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert image.dtype == np.uint8 and image in scaled.observation_space
        expected = np.rint(view * 255).astype(np.uint8).repeat(scale, axis=height).repeat(scale, axis=width)
        np.testing.assert_array_equal(image, expected)
        action = int(rng.integers(3))
        view, _, terminated, truncated, _ = plain.step(action)
        image, *_ = scaled.step(action)
        if terminated or truncated:
            view, _ = plain.reset()
            image, _ = scaled.reset()


@pytest.mark.parametrize("name", IMAGE_ENVS)
@pytest.mark.parametrize("position_signals", [False, True])
def test_scaled_envs_keep_the_contract(name: str, position_signals: bool) -> None:
    env_class, scale, _ = IMAGE_ENVS[name]
    check_env_contract(functools.partial(env_class, image_scale=scale, position_signals=position_signals), n_steps=60)


@pytest.mark.parametrize("name", IMAGE_ENVS)
def test_cnn_lstm_policy_runs_on_the_registered_env_with_its_image_scale(name: str) -> None:
    _, scale, _ = IMAGE_ENVS[name]
    env = make_vec_env(f"sb3_memory/{name}-v0", n_envs=2, seed=0, env_kwargs={"image_scale": scale})
    options: dict[str, Any] = dict(n_steps=8, batch_size=16, n_epochs=1, seq_len=8, seed=0, device="cpu")
    policy_kwargs = dict(lstm_hidden_size=16, features_extractor_kwargs={"features_dim": 32})
    model = MemoryPPO("CnnLstmPolicy", env, policy_kwargs=policy_kwargs, **options)
    model.learn(16)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (2,)
    env.close()


@pytest.mark.parametrize("image_scale", [0, -2, 1.5, True, "8"])
def test_image_scale_must_be_a_positive_integer(image_scale: Any) -> None:
    for env_class, _, _ in IMAGE_ENVS.values():
        with pytest.raises(ValueError, match="image_scale must be None"):
            env_class(image_scale=image_scale)
