"""The Gymnasium environment ``vinci/Sketch-v0``: draw a sketch one stroke per step.

The paper's MDP (Vinci, after Ha & Eck 2017 and Lillicrap et al. 2015): the state is the
frozen Sketch-RNN encoder's latent ``mu`` of the strokes so far concatenated with the
previous stroke; an action is one stroke-5 row; the reward is a pluggable function of the
whole sketch so far. See docs/environment.md for the full description.

Action ``a ∈ [-1, 1]^5`` (float32, what SB3 wants): ``dx = a0 · max_offset``,
``dy = a1 · max_offset`` (pixels), pen = argmax(a2, a3, a4) → p1 (pen stays down and draws
the next line), p2 (lift after this point) or p3 (end; see ``end_action``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from vinci_cli import limits
from vinci_cli._register import ENV_ID
from vinci_cli.errors import FieldError, InputError
from vinci_cli.model.prior import StrokePrior
from vinci_cli.model.sampling import decoder_view
from vinci_cli.model.store import load_model
from vinci_cli.rewards.registry import Reward, load_reward
from vinci_cli.rl.encoders import (
    BidirectionalEncoder,
    DrawerStateEncoder,
    Encoder,
    NoEncoder,
    StreamingEncoder,
    load_encoder_model,
)
from vinci_cli.sketch.raster import PEN_DOWN, PEN_END, PEN_UP, Canvas, downsample
from vinci_cli.sketch.strokes import (
    START_TOKEN,
    as_stroke3,
    as_stroke5,
    check_finite,
    stroke3_to_stroke5,
)
from vinci_cli.sketch.view import Sketch, StrokeLog

EncoderMode = Literal["streaming", "bidirectional", "drawer", "none"]
EndAction = Literal["never", "pen"]
ObservationMode = Literal["latent", "raster"]
RewardMode = Literal["score", "delta"]

MAX_SEED_OFFSET = 1e5
"""Largest seed offset accepted, in pixels (as :func:`vinci_cli.sketch.strokes.check_finite`)."""


@dataclass(frozen=True)
class SketchEnvConfig:
    """Hyperparameters of ``vinci/Sketch-v0`` (paper defaults where the paper has one)."""

    max_strokes: int = 200
    """Agent strokes per episode; the episode is truncated after this many (paper: 200)."""
    max_offset: float = 12.5
    """Pixels that an action of ±1 moves the pen per axis (paper: 12.5)."""
    border: int = 50
    """White margin added to each dimension of the rendered sketch, half per side (the
    paper's 50-px border, as sketch-rnn's renderer pads); used by ``render()`` and the
    raster observation."""
    line_width: int = 1
    """Line width in pixels on the canvas (paper: 1)."""
    encoder: EncoderMode = "streaming"
    """``"streaming"`` (default): constant cost per step; the forward LSTM advances one row
    per step, the backward LSTM reads the newest ``stream_window`` rows then the first
    ``stream_head`` rows (exact while the sketch has at most their sum).
    ``"bidirectional"``: the paper's exact BiLSTM re-encoding of the whole history each
    step (cost grows with the sketch). ``"drawer"`` (not in the paper): the drawer
    decoder's hidden state after reading the sketch so far (``dec_rnn_size`` values; one
    decoder step per env step), what DDPG's ``actor="head"`` reads (docs/creativity.md).
    ``"none"``: no latent (observation = previous stroke only; for measuring the canvas
    and for tests)."""
    stream_window: int = 32
    """Newest rows the streaming encoder's backward LSTM reads (before ``stream_head``)."""
    stream_head: int = 32
    """First rows of the sketch the streaming encoder's backward LSTM reads last."""
    end_action: EndAction = "never"
    """What p3 does. ``"never"`` (default): p3 is taken as p2 (lift) and every episode runs
    to ``max_strokes``, because with random or noisy pen values a third of all steps would
    end the episode and exploration would collapse to 1–3-stroke episodes. ``"pen"``: the
    paper's rule, p3 ends the episode (``terminated``) once ``min_strokes`` are drawn."""
    min_strokes: int = 0
    """With ``end_action="pen"``: p3 before this many agent strokes is taken as p2."""
    snap: bool = False
    """Round each action's offsets to whole pixels (Quick, Draw! strokes are integer pixel
    offsets). The pen then sits on the pixel grid, so strokes with |dy| < 0.5 px stay on one
    row however many there are, instead of drifting off it by their rounding residue."""
    observation: ObservationMode = "latent"
    """``"latent"``: encoder ``mu`` ⊕ previous stroke (float32). ``"raster"``: the canvas
    (ink bbox plus border) fitted into a ``raster_size`` square, uint8 ``(1, S, S)``, for
    CNN policies."""
    raster_size: int = 64
    """Side of the raster observation in pixels."""
    reward: str | Callable[..., Any] = "black-pixels"
    """A registered reward name, ``module:attr``, ``file.py:attr`` or a callable."""
    reward_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword options for the reward's factory (strings are converted by its annotations)."""
    reward_mode: RewardMode = "score"
    """``"score"`` (default): each step's reward is the reward function's score of the whole
    sketch. ``"delta"``: the change of that score since the previous step (the reset
    sketch's score is the baseline), so an episode's undiscounted return is its final score
    minus the starting one: potential-based shaping (Ng et al. 1999) of a reward given only
    for the finished sketch, which is what the paper reports. The critic's values then stop
    depending on the steps left, which the state does not show (configs/
    paper-black-pixels.toml). ``info["score"]`` is the score in both modes."""
    obs_scale: float | None = None
    """Pixels per unit of the previous stroke's offsets in the observation; None = the
    model's ``scale_factor`` (the units the Sketch-RNN decoder reads), or ``max_offset``
    without a model."""

    model: str | None = None
    """The encoder's Sketch-RNN: a model-store name, a model folder or a ``.gen.json`` path;
    None = the embedded default (``SketchEnv(model=...)`` also takes a loaded model)."""
    prior_weight: float = 0.0
    """Weight c of the prior anchor ``c · log p_prior(stroke | strokes so far)`` added to
    every step's reward (Jaques et al. 2017, "Sequence Tutor"; not in the Vinci paper): it
    keeps a fine-tuned drawer near what the drawer would draw, so the reward cannot be won
    by strokes no drawer makes (docs/creativity.md). 0: off, the paper's MDP."""
    prior: str | None = None
    """The prior's Sketch-RNN (store name, ``MODEL:CLASS``, folder or ``.gen.json``); None:
    the embedded default drawer, the uniform mixture of its classes
    (:mod:`vinci_cli.model.prior`)."""
    prior_floor: float = -30.0
    """Lowest log-density (nats per stroke) the anchor counts: one wild stroke costs at
    most ``c · 30`` instead of an unbounded amount, which would swamp the critic's targets.
    A typical stroke of the default drawer scores about −8."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "reward_options", MappingProxyType(dict(self.reward_options)))
        checks = [
            ("max_strokes", self.max_strokes >= 1, "must be >= 1"),
            ("max_offset", self.max_offset > 0, "must be > 0"),
            ("border", self.border >= 0, "must be >= 0"),
            ("line_width", self.line_width >= 1, "must be >= 1"),
            ("stream_window", self.stream_window >= 1, "must be >= 1"),
            ("stream_head", self.stream_head >= 0, "must be >= 0"),
            ("min_strokes", self.min_strokes >= 0, "must be >= 0"),
            ("raster_size", self.raster_size >= 8, "must be >= 8"),
            (
                "encoder",
                self.encoder in ("streaming", "bidirectional", "drawer", "none"),
                "must be streaming, bidirectional, drawer or none",
            ),
            ("end_action", self.end_action in ("never", "pen"), "must be never or pen"),
            ("observation", self.observation in ("latent", "raster"), "must be latent or raster"),
            ("reward_mode", self.reward_mode in ("score", "delta"), "must be score or delta"),
            ("obs_scale", self.obs_scale is None or self.obs_scale > 0, "must be > 0"),
            ("prior_weight", math.isfinite(self.prior_weight) and self.prior_weight >= 0,
             "must be a finite number >= 0"),
            ("prior_floor", math.isfinite(self.prior_floor) and self.prior_floor <= 0,
             "must be a finite number <= 0"),
        ]
        for name, ok, what in checks:
            if not ok:
                raise FieldError("env", name, f"{what}, got {getattr(self, name)!r}")
        # an episode's sketch is preallocated: bound it before anything is allocated
        too_long = limits.problem("sketch_rows", self.max_strokes, "strokes")
        if too_long:
            raise FieldError("env", "max_strokes", too_long)

    def with_overrides(self, **kwargs: Any) -> SketchEnvConfig:
        """A copy with the given fields replaced (``None`` = keep)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise InputError(
                f"{ENV_ID}: unknown option {unknown[0]!r} "
                f"(valid: {', '.join(sorted(known))})"
            )
        return replace(self, **{k: v for k, v in kwargs.items() if v is not None})


# --------------------------------------------------------------------------- the env


class SketchEnv(gym.Env):
    """
    ## Description

    Draw a sketch one stroke per step, as in the Vinci paper (after Ha & Eck 2017 and
    Lillicrap et al. 2015): the agent sees a frozen Sketch-RNN encoder's latent of the
    strokes so far and the previous stroke, adds one stroke-5 row, and is paid a pluggable
    reward's score of the whole sketch. Episodes may start from a seed drawing (a shape or
    a person's strokes), which the agent then continues.

    ## Action Space

    ``Box(-1, 1, (5,), float32)``: ``dx = a[0]·max_offset``, ``dy = a[1]·max_offset``
    (pixels; whole pixels with ``snap``), pen = argmax(a[2], a[3], a[4]): p1 (pen down, the
    next segment is drawn), p2 (lift after this point) or p3 (end; see ``end_action``).

    ## Observation Space

    ``observation="latent"`` (default): ``Box(float32)`` of ``z_size + 5`` values, the
    encoder's ``mu`` of the sketch so far ⊕ the previous stroke (offsets divided by the
    model's ``scale_factor``, pen one-hot); bounds are finite (|mu| is bounded by the
    encoder's weights). ``encoder="none"``: the previous stroke alone (5 values).
    ``observation="raster"``: ``Box(0, 255, (1, S, S), uint8)``, the canvas fitted into a
    ``raster_size`` square.

    ## Rewards

    The reward plugin's score of the whole sketch after each step (``reward_mode="score"``,
    the paper's), or its change since the previous step (``"delta"``: an episode's return is
    the final score minus the starting one). ``info["score"]`` is the score in both modes.
    With ``prior_weight`` c > 0, each step also earns ``c · max(log p_prior(stroke |
    sketch so far), prior_floor)`` under a drawer (``info["prior_log_prob"]``).
    Rewards are found through the ``vinci.rewards`` entry points (docs/rewards.md).

    ## Starting State

    An empty page, or ``options["seed_strokes"]`` (stroke-3 or stroke-5 in pixels) drawn on
    the canvas and encoded into the first observation. Nothing in the start is random.

    ## Episode End

    Truncation after ``max_strokes`` agent strokes (the paper's 200; the registered time
    limit is the same). Termination on p3 only with ``end_action="pen"`` after
    ``min_strokes``; by default p3 is taken as a lift so every episode runs to the limit.

    ## Arguments

    ``gymnasium.make("vinci/Sketch-v0", render_mode=None, *, model=None, config=None,
    **options)``: ``options`` are :class:`SketchEnvConfig` fields (``reward``,
    ``reward_options``, ``max_strokes``, ``max_offset``, ``encoder``, ``snap``,
    ``reward_mode`` …; None keeps the default), ``config`` a whole :class:`SketchEnvConfig`,
    ``model`` a :class:`~vinci_cli.model.sketch_rnn.SketchRNN`, a model-store name or path,
    or None for ``config.model`` (the embedded default when that is None too; not loaded
    when ``encoder="none"``). ``render_mode="rgb_array"`` renders the ink bbox plus border.

    ## Version History

    * v0: the paper's MDP, with streaming/bidirectional encoders, snap and delta rewards.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        model: Any = None,
        config: SketchEnvConfig | None = None,
        **options: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InputError(f"{ENV_ID}: render_mode {render_mode!r} (use 'rgb_array')")
        self.render_mode = render_mode
        cfg = (config or SketchEnvConfig()).with_overrides(**options)
        self.config = cfg

        model = cfg.model if model is None else model
        if cfg.encoder == "none":
            self.model = None if model is None or isinstance(model, str) else model
            self._encoder: Encoder = NoEncoder()
        else:
            self.model = load_encoder_model(model)
            z_size = int(self.model.config.z_size)
            if cfg.encoder == "drawer":
                self._encoder = DrawerStateEncoder(self.model)
            elif cfg.encoder == "bidirectional":
                self._encoder = BidirectionalEncoder(self.model, z_size)
            else:
                self._encoder = StreamingEncoder(
                    self.model, z_size, cfg.stream_window, cfg.stream_head
                )
        if cfg.obs_scale is not None:
            self.obs_scale = float(cfg.obs_scale)
        elif self.model is not None:
            self.obs_scale = float(self.model.config.scale_factor)
        else:
            self.obs_scale = float(cfg.max_offset)
        # model units per pixel, for the encoder's input
        self._model_scale = float(self.model.config.scale_factor) if self.model is not None else 1.0

        self.reward_fn: Reward = load_reward(cfg.reward, cfg.reward_options)
        self.prior: StrokePrior | None = None
        if cfg.prior_weight > 0:
            self.prior = StrokePrior(load_model(cfg.prior or "default"))

        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        if cfg.observation == "raster":
            s = cfg.raster_size
            self.observation_space = spaces.Box(0, 255, shape=(1, s, s), dtype=np.uint8)
        else:
            # finite bounds: |mu| <= |W|·1 + |b| since the LSTM's h lies in (-1, 1); seed
            # offsets are refused beyond MAX_SEED_OFFSET pixels; pen values are one-hot
            off = MAX_SEED_OFFSET / self.obs_scale
            high = np.concatenate([self._encoder.latent_bound(), [off, off, 1.0, 1.0, 1.0]]).astype(
                np.float32
            )
            low = np.concatenate([-high[:-3], [0.0, 0.0, 0.0]]).astype(np.float32)
            self.observation_space = spaces.Box(low, high, dtype=np.float32)

        self.canvas = Canvas(line_width=cfg.line_width)
        self._log = StrokeLog(cfg.max_strokes + 64)
        self.sketch = Sketch(self.canvas, self._log, 0)
        self._latent = np.zeros(self._encoder.z_size, dtype=np.float32)
        self._prev_obs = self._obs_row(START_TOKEN)
        self._t = 0
        self._done = True
        self._score: float | None = None

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode, optionally from ``options["seed_strokes"]`` (stroke-3 or
        stroke-5, pixels): the seed is drawn onto the canvas and encoded into the first
        observation. Nothing here is random, but ``seed`` seeds ``self.np_random``."""
        super().reset(seed=seed)
        options = dict(options or {})
        seed_rows = _seed_rows(options.pop("seed_strokes", None))
        if options:
            raise InputError(
                f"{ENV_ID} reset: unknown option(s) {', '.join(sorted(options))} "
                "(valid: seed_strokes)"
            )
        self.canvas.reset()
        self._log.clear()
        self.canvas.draw(seed_rows)
        self._log.extend(seed_rows)
        self.sketch = Sketch(self.canvas, self._log, len(seed_rows))
        if isinstance(self._encoder, DrawerStateEncoder):
            self._encoder.rng = self.np_random  # the episode's class on a blank page
        self._latent = self._encoder.reset(self._normalise(seed_rows))
        self._prev_obs = self._obs_row(seed_rows[-1] if len(seed_rows) else START_TOKEN)
        self._t = 0
        self._done = False
        self.reward_fn.reset()
        if self.prior is not None:
            # the prior reads the seed as a drawer does (simplified), so that a densely
            # drawn figure does not look like a finished drawing to it
            self.prior.reset(decoder_view(as_stroke3(seed_rows[:, [0, 1, 3]])))
        self._score = (float(self.reward_fn(self.sketch)) if self.config.reward_mode == "delta"
                       else None)
        return self._observation(), self._info(None)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError(f"{ENV_ID}: step() after the episode ended; call reset()")
        a = np.asarray(action, dtype=np.float32)
        if a.size != 5:
            raise ValueError(f"{ENV_ID}: action needs 5 values, got shape {a.shape}")
        row = self._row(a.reshape(5))
        dx, dy, p1, _, p3 = row.tolist()
        terminated = p3 == 1.0
        self.canvas.step(dx, dy, PEN_END if terminated else (PEN_DOWN if p1 == 1.0 else PEN_UP))
        self._log.append(row)
        self._t += 1
        if not terminated and self._encoder.z_size:
            # an end row is not encoded (sketch-rnn encodes the sketch up to its end)
            self._latent = self._encoder.push(self._normalise(row[None])[0])
        self._prev_obs = self._obs_row(row)
        score = float(self.reward_fn(self.sketch))
        reward = score
        if self._score is not None:  # reward_mode "delta"
            reward, self._score = score - self._score, score
        log_prior = None
        if self.prior is not None:
            log_prior = (self.prior.end_log_prob() if terminated
                         else self.prior.log_prob((dx, dy, row[3])))
            reward += self.config.prior_weight * max(log_prior, self.config.prior_floor)
        truncated = not terminated and self._t >= self.config.max_strokes
        self._done = terminated or truncated
        info = self._info(row)
        info["score"] = score
        if log_prior is not None:
            info["prior_log_prob"] = log_prior
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: the ink bbox plus the border (half per side), ``(H, W, 3)`` uint8."""
        if self.render_mode is None:
            return None
        gray = self.canvas.crop(self.config.border // 2)
        return np.repeat(gray[:, :, None], 3, axis=2)

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ helpers

    @property
    def agent_steps(self) -> int:
        """Strokes the agent drew so far this episode (seed rows not counted); the sketch
        itself is ``self.sketch.strokes``."""
        return self._t

    def stroke3(self) -> NDArray[np.float32]:
        """The episode's sketch (seed + agent) as stroke-3 in pixels."""
        return self.sketch.stroke3()

    def action_to_stroke(self, action: Any) -> NDArray[np.float32]:
        """The stroke-5 row (pixels) that ``action`` becomes now (``end_action`` applied)."""
        return self._row(np.asarray(action, dtype=np.float32).reshape(5))

    def _row(self, a: NDArray[np.float32]) -> NDArray[np.float32]:
        """The stroke-5 row (pixels) of a 5-value action: clip to [-1, 1], scale the
        offsets, argmax the pen (ties go to the first), apply ``end_action``."""
        v0, v1, v2, v3, v4 = a.tolist()
        if not all(map(math.isfinite, (v0, v1, v2, v3, v4))):
            raise ValueError(f"{ENV_ID}: action holds NaN or infinite values")
        cfg = self.config
        pen = 0 if v2 >= v3 and v2 >= v4 else (1 if v3 >= v4 else 2)
        if pen == 2 and (cfg.end_action == "never" or self._t < cfg.min_strokes):
            pen = 1  # p3 taken as a lift
        row = np.zeros(5, dtype=np.float32)
        if pen != 2:  # an end row carries no offset
            row[0] = min(max(v0, -1.0), 1.0) * cfg.max_offset
            row[1] = min(max(v1, -1.0), 1.0) * cfg.max_offset
            if cfg.snap:
                row[0:2] = np.floor(row[0:2] + 0.5)  # half-up, as raster.to_pixel
        row[2 + pen] = 1.0
        return row

    def _normalise(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        out = np.array(rows, dtype=np.float32, copy=True).reshape(-1, 5)
        out[:, 0:2] /= np.float32(self._model_scale)
        return out

    def _obs_row(self, row: NDArray[np.float32]) -> NDArray[np.float32]:
        out = np.array(row, dtype=np.float32, copy=True)
        out[0:2] /= np.float32(self.obs_scale)
        return out

    def _observation(self) -> NDArray[Any]:
        if self.config.observation == "raster":
            image = self.canvas.crop(self.config.border // 2)
            return downsample(image, self.config.raster_size)[None]
        return np.concatenate([self._latent, self._prev_obs]).astype(np.float32, copy=False)

    def _info(self, row: NDArray[np.float32] | None) -> dict[str, Any]:
        info: dict[str, Any] = {
            "strokes": self._t,
            "n_seed": self.sketch.n_seed,
            "ink_pixels": self.canvas.ink_pixels,
        }
        label = getattr(self._encoder, "label", None)
        if label is not None:
            info["class"] = self.model.config.classes[label]
        comps = self.reward_fn.components if row is not None else None
        if comps:
            info["reward_components"] = comps
        return info


def _seed_rows(seed: Any) -> NDArray[np.float32]:
    """Seed strokes (stroke-3 or stroke-5, pixels) as stroke-5 rows without an end row."""
    if seed is None:
        return np.zeros((0, 5), dtype=np.float32)
    try:
        arr = check_finite(np.asarray(seed, dtype=np.float32), MAX_SEED_OFFSET)
        if arr.size == 0:
            return np.zeros((0, 5), dtype=np.float32)
        if arr.ndim == 2 and arr.shape[1] == 3:
            return stroke3_to_stroke5(as_stroke3(arr), end=False)
        rows = as_stroke5(arr)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{ENV_ID} reset: options['seed_strokes']: {exc}") from exc
    pen = np.argmax(rows[:, 2:5], axis=1)
    ends = np.flatnonzero(pen == 2)
    n = int(ends[0]) if len(ends) else len(rows)  # the seed is a beginning, not an end
    onehot = np.zeros((n, 5), dtype=np.float32)
    onehot[:, 0:2] = rows[:n, 0:2]
    onehot[np.arange(n), 2 + pen[:n]] = 1.0
    return onehot
