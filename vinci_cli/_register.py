"""Register Vinci's environments with Gymnasium (runs on ``import vinci_cli``)."""

from __future__ import annotations

ENV_ID = "vinci/Sketch-v0"
MAX_EPISODE_STEPS = 200
"""The paper's episode length in strokes (``SketchEnvConfig.max_strokes``' default)."""


def register_envs() -> None:
    """Register ``vinci/Sketch-v0`` once; the entry point is imported only on ``make``."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a hard dependency
        return
    if ENV_ID not in gymnasium.registry:
        # with its time limit, as Gymnasium's own environments are registered
        gymnasium.register(id=ENV_ID, entry_point="vinci_cli.rl.env:SketchEnv",
                           max_episode_steps=MAX_EPISODE_STEPS)


register_envs()
