"""The weather of an episode: the configured one, or for ``scene.weather = "mixed"`` one of
``config.WEATHERS`` drawn by the episode's seed with ``scene.weather_shares``."""

from __future__ import annotations

import functools

import numpy as np

from ..config import WEATHERS, SceneConfig


def episode_weather(scene: SceneConfig, episode_seed: int) -> str:
    """The weather of episode `episode_seed` under `scene` (one of WEATHERS)."""
    if scene.weather != "mixed":
        return scene.weather
    return drawn_weather(tuple(scene.weather_shares[w] for w in WEATHERS), int(episode_seed))


@functools.lru_cache(maxsize=4096)
def drawn_weather(shares: tuple, episode_seed: int) -> str:
    """One of WEATHERS drawn by `episode_seed` with `shares` (cached: every sensor of every frame asks)."""
    cdf = np.cumsum(shares)
    u = np.random.default_rng([episode_seed, 0x3EA]).random() * cdf[-1]
    return WEATHERS[min(int(np.searchsorted(cdf, u, side="right")), len(WEATHERS) - 1)]
