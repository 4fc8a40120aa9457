"""The paper's two rewards (Vinci, section on experiments), clipped to [-1, 1].

Both read only the canvas's incremental bbox and ink count, so a call costs O(1).
They are registered in the root ``pyproject.toml`` under the entry-point group
``vinci.rewards``, the same path as any third-party plugin.
"""

from __future__ import annotations

from typing import Any, ClassVar

from vinci_cli.sketch.view import Sketch

EMPTY_REWARD = -1.0
"""What both rewards give a sketch with no ink yet: nothing rendered is the worst case."""


def _clip(value: float) -> float:
    return max(-1.0, min(1.0, value))


class Pixels:
    """pixels: (N_gen − N_ref) / N_ref, the rendered sketch's pixel count against a reference."""

    description = (
        "(N_gen - N_ref)/N_ref: pixel count of the rendered sketch with its 50-px border "
        "against the paper's 90x158 reference (bigger drawings score higher)"
    )
    # Trained with the defaults: continuous offsets and the per-step score learn it on 5 of
    # 5 seeds in 20 episodes (docs/paper-results.md), and black-pixels' settings break it.
    preset: ClassVar[dict[str, dict[str, Any]]] = {}

    def __init__(self, n_ref: int = 14_220, border: int = 50) -> None:
        """``n_ref``: the reference pixel count (the paper's 90×158 = 14,220);
        ``border``: white margin added to each dimension (sketch-rnn's renderer pads 50,
        25 px per side)."""
        if n_ref <= 0:
            raise ValueError(f"n_ref must be positive, got {n_ref}")
        if border < 0:
            raise ValueError(f"border must be >= 0, got {border}")
        self.n_ref = n_ref
        self.border = border

    def __call__(self, sketch: Sketch) -> float:
        box = sketch.bbox
        if box is None:
            return EMPTY_REWARD
        n_gen = (box.width + self.border) * (box.height + self.border)
        return _clip((n_gen - self.n_ref) / self.n_ref)


class BlackPixels:
    """black-pixels: (2·N_black − N_gen) / N_gen, the ink share of the sketch's bbox."""

    description = (
        "(2*N_black - N_gen)/N_gen: ink pixels against the pixels of the sketch's bbox "
        "without border (+1 all ink, -1 no ink)"
    )
    # Its optimum is a one-pixel-thin axis-aligned line or a dot, which the defaults never
    # find (docs/ddpg.md, "What made black-pixels learnable"): whole-pixel offsets, the
    # score's change as the step reward, the paper's noise sigma 0.2 read in pixels
    # (0.2 / 12.5) for the offsets, and a pull of the offsets towards zero.
    preset: ClassVar[dict[str, dict[str, Any]]] = {
        "env": {"snap": True, "reward_mode": "delta"},
        "ddpg": {"noise_offset_sigma": 0.016, "offset_l2": 3.0},
    }

    def __call__(self, sketch: Sketch) -> float:
        box = sketch.bbox
        if box is None:
            return EMPTY_REWARD
        n_gen = box.area
        return _clip((2 * sketch.ink_pixels - n_gen) / n_gen)
