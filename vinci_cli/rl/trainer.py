"""The DDPG training run: run directory, metrics, checkpoints, resume, evaluation.

A run directory holds::

    config.json        every hyperparameter (TrainConfig with its DDPGConfig)
    metrics.csv        one row per episode, appended and flushed as each episode ends
    summary.json       reward, episodes, final/best/eval reward
    reward_curve.png   final reward per episode (the paper's figures 7b/8b)
    sketch.svg/.png    the greedy target actor's sketch (figures 7a/8a)
    checkpoint.json    trainer state (episode, steps, RNG states, best reward) → names the
    checkpoint-N.safetensors   weights of actor, critic, targets and the Adam moments

``checkpoint.json`` is written last and atomically, so it always names a complete weights
file. The replay buffer is not saved: a resumed run refills it (updates restart once it
holds ``learning_starts`` transitions again), so a resumed run is not bit-identical to an
uninterrupted one.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from vinci_cli import fileio
from vinci_cli.errors import InputError, PluginError, VinciError
from vinci_cli.rl.ddpg import (
    ACTION_DIM,
    DDPGAgent,
    DDPGConfig,
    ReplayBuffer,
    make_noise,
    noise_sigma_at,
    noise_sigmas,
)
from vinci_cli.seeding import derive_seed

METRICS_COLUMNS = ("episode", "steps", "final_reward", "mean_reward", "actor_loss",
                   "critic_loss", "wall_s")
ENV_ID = "vinci/Sketch-v0"


@dataclass(frozen=True)
class TrainConfig:
    """One training run: environment, reward, agent and bookkeeping."""

    reward: str = "black-pixels"
    """Reward spec: a registered name, ``module.path:attr`` or ``path/to/file.py:attr``."""
    reward_options: dict[str, Any] = field(default_factory=dict)
    """Keyword options of the reward factory (``--reward-opt KEY=VALUE``)."""
    episodes: int = 100
    """Episodes to train."""
    seed: int = 0
    """Master seed: networks, noise, replay sampling and episode resets derive from it."""
    max_strokes: int = 200
    """Episode length cap (truncation), the paper's 200 strokes."""
    max_offset: float = 12.5
    """Largest |dx|, |dy| of one stroke in pixels (the paper's 12.5)."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """Further keyword arguments of ``vinci/Sketch-v0`` (e.g. its encoder choice)."""
    seed_shapes: tuple[str, ...] = ()
    """Seed shapes (``vinci_cli.sketch.shapes`` names) episodes start from, round robin; empty: a
    blank page. Training on seeds is what a Torrance-style test later asks of the agent."""
    device: str = "auto"
    """``auto``, ``cpu`` or ``cuda`` for the networks."""
    checkpoint_every: int = 10
    """Episodes between checkpoints (one is always written at the end and on Ctrl-C)."""
    eval_episodes: int = 1
    """Greedy target-actor episodes for ``eval_reward`` at the end of the run."""
    threshold: float = 0.9
    """Reward that counts as solved for ``episodes_to_threshold``."""
    threads: int | None = 1
    """torch CPU threads (None: torch's default). One by default: a batch-64 update is
    latency-bound, and on a small or shared CPU a second thread mostly waits (see
    docs/benchmarks.md)."""
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    """The agent's hyperparameters."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise InputError(f"--episodes: must be >= 1, got {self.episodes}")
        if self.max_strokes < 1:
            raise InputError(f"--max-strokes: must be >= 1, got {self.max_strokes}")
        if not (math.isfinite(self.max_offset) and self.max_offset > 0):
            raise InputError(f"--max-offset: must be > 0, got {self.max_offset}")
        if self.checkpoint_every < 1 or self.eval_episodes < 1:
            raise InputError("checkpoint_every and eval_episodes must be >= 1")
        # Lists come back from JSON/TOML; the frozen config keeps a tuple.
        object.__setattr__(self, "seed_shapes", tuple(self.seed_shapes))
        if self.seed_shapes:
            from vinci_cli.sketch.shapes import seed_shape

            for name in self.seed_shapes:
                seed_shape(name)  # an unknown name raises an InputError listing the valid ones

    def episode_seed_strokes(self, episode: int) -> np.ndarray | None:
        """The seed drawing episode ``episode`` (0-based) starts from, or None."""
        if not self.seed_shapes:
            return None
        from vinci_cli.sketch.shapes import seed_shape

        return seed_shape(self.seed_shapes[episode % len(self.seed_shapes)])

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "ddpg"}
        out["reward_options"] = dict(self.reward_options)
        out["env_options"] = dict(self.env_options)
        out["seed_shapes"] = list(self.seed_shapes)
        out["ddpg"] = self.ddpg.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> TrainConfig:
        """Build from a (possibly partial) mapping; unknown keys raise one ``InputError``."""
        data = dict(data)
        ddpg_data = dict(data.pop("ddpg", {}) or {})
        train_names = {f.name for f in fields(cls)} - {"ddpg"}
        ddpg_names = {f.name for f in fields(DDPGConfig)}
        for key in list(data):  # flat DDPG keys are accepted too
            if key not in train_names and key in ddpg_names:
                ddpg_data[key] = data.pop(key)
        unknown = sorted(set(data) - train_names) + sorted(set(ddpg_data) - ddpg_names)
        if unknown:
            raise InputError(
                f"{where}: unknown key(s) {', '.join(unknown)} "
                f"(valid: {', '.join(sorted(train_names | ddpg_names))})"
            )
        try:
            return cls(**data, ddpg=DDPGConfig(**ddpg_data))
        except TypeError as exc:
            raise InputError(f"{where}: {exc}") from None


def merge_config(base: TrainConfig, train: dict[str, Any], ddpg: dict[str, Any]) -> TrainConfig:
    """``base`` with the non-None values of ``train`` / ``ddpg`` replaced (CLI > file > default)."""
    d = {k: v for k, v in ddpg.items() if v is not None}
    t = {k: v for k, v in train.items() if v is not None}
    new_ddpg = dataclasses.replace(base.ddpg, **d) if d else base.ddpg
    return dataclasses.replace(base, **t, ddpg=new_ddpg)


def load_toml_config(path: str | Path) -> TrainConfig:
    """A :class:`TrainConfig` from a TOML file (top-level keys, optional ``[ddpg]`` table)."""
    import tomllib

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"--config {str(p)!r}: no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {str(p)!r}: not valid TOML ({exc})") from None
    return TrainConfig.from_dict(data, where=f"--config {str(p)!r}")


# ---------------------------------------------------------------- results


class EpisodeStats(NamedTuple):
    """One finished training episode (a metrics.csv row)."""

    episode: int
    steps: int
    final_reward: float
    mean_reward: float
    actor_loss: float
    critic_loss: float
    wall_s: float
    best_reward: float
    total_episodes: int


class TrainSummary(NamedTuple):
    """What ``train`` returns (and writes as summary.json)."""

    run_dir: Path
    reward: str
    episodes: int
    final_reward: float | None
    best_reward: float | None
    eval_reward: float | None
    episodes_to_threshold: int | None
    wall_s: float
    interrupted: bool

    def to_json(self) -> dict[str, Any]:
        return {"reward": self.reward, "episodes": self.episodes,
                "final_reward": self.final_reward, "best_reward": self.best_reward,
                "eval_reward": self.eval_reward,
                "episodes_to_threshold": self.episodes_to_threshold,
                "wall_s": round(self.wall_s, 3), "interrupted": self.interrupted}


class EpisodeResult(NamedTuple):
    strokes: np.ndarray
    """stroke-3 in pixels."""
    final_reward: float
    mean_reward: float
    steps: int


# ---------------------------------------------------------------- environment glue


def make_env(config: TrainConfig) -> Any:
    """``gymnasium.make("vinci/Sketch-v0", ...)`` for this configuration."""
    import gymnasium

    import vinci_cli  # noqa: F401  (registers the environment)

    kwargs = dict(config.env_options)
    kwargs.update(reward=config.reward, reward_options=dict(config.reward_options),
                  max_strokes=config.max_strokes, max_offset=config.max_offset)
    try:
        return gymnasium.make(ENV_ID, disable_env_checker=True, **kwargs)
    except TypeError as exc:
        raise InputError(f"environment options: {exc}") from None


def episode_strokes(env: Any) -> np.ndarray:
    """The env's current sketch as stroke-3 pixels (seed rows included)."""
    from vinci_cli.sketch.strokes import stroke5_to_stroke3

    base = env.unwrapped
    if callable(getattr(base, "stroke3", None)):
        return np.asarray(base.stroke3(), np.float32)
    return stroke5_to_stroke3(np.asarray(base.sketch.strokes, np.float32))


def _obs_dim(env: Any) -> int:
    shape = env.observation_space.shape
    if shape is None or len(shape) != 1:
        raise InputError(f"the DDPG agent needs a flat vector observation, got shape {shape}")
    return int(shape[0])


def run_episode(env: Any, policy: Callable[[np.ndarray], np.ndarray], seed: int | None,
                seed_strokes: np.ndarray | None = None,
                on_step: Callable[..., None] | None = None) -> EpisodeResult:
    """Play one episode; ``on_step(obs, action, reward, next_obs, terminated)`` per step."""
    options = {"seed_strokes": seed_strokes} if seed_strokes is not None else None
    obs, _ = env.reset(seed=seed, options=options)
    total, steps, score = 0.0, 0, 0.0
    while True:
        action = policy(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        reward = float(reward)
        # the sketch's score (the reward itself unless the env rewards score changes)
        score = float(info.get("score", reward))
        total += score
        steps += 1
        if on_step is not None:
            on_step(obs, action, reward, next_obs, terminated)
        obs = next_obs
        if terminated or truncated:
            break
    return EpisodeResult(episode_strokes(env), score, total / steps, steps)


# ---------------------------------------------------------------- run directory


def _fmt(x: float) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.6g}"


def read_metrics(path: Path) -> list[dict[str, str]]:
    """The rows of a run's metrics.csv (empty when there is none)."""
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _write_metrics(path: Path, rows: list[dict[str, str]]) -> None:
    with fileio.atomic_open(path, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=METRICS_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def plot_reward_curve(path: Path, rewards: list[float], title: str) -> None:
    """Final reward per episode (figures 7b/8b of the paper) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3), dpi=100)
    ax.plot(range(1, len(rewards) + 1), rewards, lw=1.2)
    ax.set_xlabel("episode")
    ax.set_ylabel("final reward")
    ax.set_ylim(-1.05, 1.05)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    fileio.write_bytes(path, buf.getvalue())


def save_sketch(stem: Path, strokes: np.ndarray) -> None:
    """``stem``.svg and ``stem``.png of a stroke-3 sketch (an empty one is drawn blank)."""
    from vinci_cli.sketch.render import write_sketches

    strokes = strokes if len(strokes) else np.zeros((1, 3), np.float32)
    write_sketches(stem.with_suffix(".svg"), [strokes])
    write_sketches(stem.with_suffix(".png"), [strokes])


class _Checkpoint(NamedTuple):
    state: dict[str, Any]
    tensors: dict[str, torch.Tensor]


def _save_checkpoint(run_dir: Path, agent: DDPGAgent, state: dict[str, Any],
                     buffer: ReplayBuffer) -> None:
    from safetensors.torch import save

    name = f"checkpoint-{state['episode']}.safetensors"
    fileio.write_bytes(run_dir / name, save(agent.state_tensors()))
    # the replay buffer too, so that --resume continues exactly where the run stopped
    replay = f"replay-{state['episode']}.npz"
    raw = io.BytesIO()
    np.savez(raw, **buffer.state_arrays())
    fileio.write_bytes(run_dir / replay, raw.getvalue())
    fileio.write_json(run_dir / "checkpoint.json", {**state, "weights": name, "replay": replay})
    keep = {name, replay}
    for old in (*run_dir.glob("checkpoint-*.safetensors"), *run_dir.glob("replay-*.npz")):
        if old.name not in keep:  # keep only the ones named
            old.unlink(missing_ok=True)


def _load_checkpoint(run_dir: Path) -> _Checkpoint:
    from safetensors.torch import load

    meta = run_dir / "checkpoint.json"
    if not meta.exists():
        raise InputError(f"run directory {str(run_dir)!r}: no checkpoint.json (not a Vinci run?)")
    try:
        state = json.loads(meta.read_text(encoding="utf-8"))
        tensors = load((run_dir / state["weights"]).read_bytes())
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"run directory {str(run_dir)!r}: unreadable checkpoint ({exc})") from None
    return _Checkpoint(state, tensors)


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` saved in ``run_dir/config.json``."""
    p = Path(run_dir) / "config.json"
    if not p.is_file():
        raise InputError(f"run directory {str(run_dir)!r}: no config.json (not a Vinci run?)")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise InputError(f"{str(p)!r}: not valid JSON ({exc})") from None
    return TrainConfig.from_dict(data["train"], where=str(p))


def default_run_dir(config: TrainConfig) -> Path:
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in config.reward)[:40]
    return Path("runs") / f"train-{safe}-{time.strftime('%Y%m%d-%H%M%S')}"


# ---------------------------------------------------------------- training


def _resolve(config: TrainConfig) -> torch.device:
    from vinci_cli.device import resolve_device

    return resolve_device(config.device)


def build_agent(config: TrainConfig, obs_dim: int, device: torch.device) -> DDPGAgent:
    agent = DDPGAgent(obs_dim, config.ddpg, seed=derive_seed(config.seed, 1, 0), device=device)
    if config.ddpg.actor_init is not None:
        from vinci_cli.model.store import load_model

        agent.init_actor_from(load_model(config.ddpg.actor_init), config.max_offset)
    return agent


def train(config: TrainConfig, run_dir: str | Path,
          progress_callback: Callable[[EpisodeStats], None] | None = None,
          resume: bool = False) -> TrainSummary:
    """Train DDPG for ``config.episodes`` episodes, writing the run directory as it goes.

    ``resume=True`` continues from ``run_dir``'s checkpoint. KeyboardInterrupt (Ctrl-C or
    raised by ``progress_callback``) saves a checkpoint and returns with ``interrupted=True``.
    Any error (e.g. a reward plugin's :class:`PluginError`) saves a checkpoint first and is
    re-raised, so the run directory keeps everything written so far.
    """
    run_dir = Path(run_dir)
    device = _resolve(config)
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    env = make_env(config)
    try:
        return _train(config, run_dir, env, device, progress_callback, resume)
    finally:
        env.close()


def _pinned(config: TrainConfig, env: Any) -> TrainConfig:
    """``config`` with every environment option in effect written out, so that a saved run
    keeps its environment when a default changes later."""
    from vinci_cli.rl.env import SketchEnvConfig

    env_cfg = getattr(env.unwrapped, "config", None)
    if not isinstance(env_cfg, SketchEnvConfig):
        return config
    owned = {"reward", "reward_options", "max_strokes", "max_offset"}  # TrainConfig's own
    in_effect = {f.name: getattr(env_cfg, f.name) for f in dataclasses.fields(env_cfg)
                 if f.name not in owned}
    return dataclasses.replace(config, env_options={**in_effect, **config.env_options})


def _train(config: TrainConfig, run_dir: Path, env: Any, device: torch.device,
           progress_callback: Callable[[EpisodeStats], None] | None,
           resume: bool) -> TrainSummary:
    obs_dim = _obs_dim(env)
    agent = build_agent(config, obs_dim, device)
    cfg = config.ddpg
    buffer = ReplayBuffer(min(cfg.buffer_size, config.episodes * config.max_strokes), obs_dim,
                          ACTION_DIM, np.random.default_rng(derive_seed(config.seed, 2, 0)),
                          cfg.batch_size)
    noise_rng = np.random.default_rng(derive_seed(config.seed, 3, 0))
    noise = make_noise(cfg, noise_rng)
    metrics_path = run_dir / "metrics.csv"
    start_episode, total_steps, best, wall0 = 0, 0, -math.inf, 0.0
    if resume:
        ck = _load_checkpoint(run_dir)
        agent.load_state_tensors(ck.tensors)
        st = ck.state
        start_episode, total_steps = int(st["episode"]), int(st["total_steps"])
        best = float(st["best_reward"]) if st.get("best_reward") is not None else -math.inf
        wall0, agent.updates = float(st.get("wall_s", 0.0)), int(st.get("updates", 0))
        buffer.rng.bit_generator.state = st["rng"]["replay"]
        if st.get("replay"):  # older checkpoints have none: the buffer refills
            try:
                with np.load(run_dir / st["replay"]) as arrays:
                    buffer.load_state_arrays(dict(arrays))
            except (OSError, KeyError, ValueError) as exc:
                raise InputError(f"run directory {str(run_dir)!r}: unreadable replay buffer "
                                 f"{st['replay']!r} ({exc})") from None
        noise_rng.bit_generator.state = st["rng"]["noise"]
        rows = read_metrics(metrics_path)[:start_episode]
        _write_metrics(metrics_path, rows)  # drop rows after the checkpoint
        rewards = [float(r["final_reward"]) for r in rows]
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        if (run_dir / "checkpoint.json").exists():
            raise InputError(f"--run-dir {str(run_dir)!r} already holds a run (use --resume)")
        _write_metrics(metrics_path, [])
        rewards = []
    fileio.write_json(run_dir / "config.json", {"train": _pinned(config, env).to_dict(),
                                                "obs_dim": obs_dim, "device": str(device)})

    def state(episode: int) -> dict[str, Any]:
        return {"episode": episode, "total_steps": total_steps, "updates": agent.updates,
                "best_reward": best if math.isfinite(best) else None,
                "wall_s": wall0 + time.perf_counter() - t_start,
                "rng": {"replay": buffer.rng.bit_generator.state,
                        "noise": noise_rng.bit_generator.state}}

    t_start = time.perf_counter()
    episode = start_episode
    interrupted = False
    first_solved = next((i + 1 for i, r in enumerate(rewards) if r >= config.threshold), None)
    losses: list[tuple[float, float]] = []

    def on_step(obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool) -> None:
        nonlocal total_steps
        buffer.add(obs, action, reward, next_obs, terminated)
        total_steps += 1
        if (total_steps >= cfg.learning_starts and len(buffer) >= cfg.batch_size
                and total_steps % cfg.train_freq == 0):
            for _ in range(cfg.gradient_steps):
                losses.append(agent.update(buffer.sample()))

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.clip(agent.act(obs) + noise(), -1.0, 1.0).astype(np.float32)

    try:
        with metrics_path.open("a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            while episode < config.episodes:
                t_ep = time.perf_counter()
                noise.reset()
                noise.sigma = noise_sigmas(cfg, noise_sigma_at(cfg, episode, config.episodes))
                losses.clear()
                res = run_episode(env, policy, derive_seed(config.seed, 4, episode),
                                  config.episode_seed_strokes(episode), on_step=on_step)
                episode += 1
                rewards.append(res.final_reward)
                best = max(best, res.final_reward)
                if first_solved is None and res.final_reward >= config.threshold:
                    first_solved = episode
                a_l = float(np.mean([x[0] for x in losses])) if losses else math.nan
                c_l = float(np.mean([x[1] for x in losses])) if losses else math.nan
                wall = time.perf_counter() - t_ep
                writer.writerow([episode, res.steps, _fmt(res.final_reward),
                                 _fmt(res.mean_reward), _fmt(a_l), _fmt(c_l), f"{wall:.3f}"])
                fh.flush()
                os.fsync(fh.fileno())
                if episode % config.checkpoint_every == 0 and episode < config.episodes:
                    _save_checkpoint(run_dir, agent, state(episode), buffer)
                if progress_callback is not None:
                    progress_callback(EpisodeStats(episode, res.steps, res.final_reward,
                                                   res.mean_reward, a_l, c_l, wall, best,
                                                   config.episodes))
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:
        _save_checkpoint(run_dir, agent, state(episode), buffer)
        _write_summary(run_dir, config, rewards, best, None, first_solved,
                       wall0 + time.perf_counter() - t_start, interrupted=False, failed=True)
        raise
    _save_checkpoint(run_dir, agent, state(episode), buffer)
    eval_reward = None
    if not interrupted:
        eval_reward = _final_artifacts(run_dir, config, env, agent, rewards)
    return _write_summary(run_dir, config, rewards, best, eval_reward, first_solved,
                          wall0 + time.perf_counter() - t_start, interrupted)


def _final_artifacts(run_dir: Path, config: TrainConfig, env: Any, agent: DDPGAgent,
                     rewards: list[float]) -> float:
    evals = [run_episode(env, lambda o: agent.act(o, target=True), derive_seed(config.seed, 5, i),
                         config.episode_seed_strokes(i)) for i in range(config.eval_episodes)]
    save_sketch(run_dir / "sketch", evals[0].strokes)
    plot_reward_curve(run_dir / "reward_curve.png", rewards,
                      f"DDPG on {config.reward} (seed {config.seed})")
    return float(np.mean([e.final_reward for e in evals]))


def _write_summary(run_dir: Path, config: TrainConfig, rewards: list[float], best: float,
                   eval_reward: float | None, first_solved: int | None, wall: float,
                   interrupted: bool, failed: bool = False) -> TrainSummary:
    summary = TrainSummary(run_dir, config.reward, len(rewards),
                           rewards[-1] if rewards else None,
                           best if math.isfinite(best) else None, eval_reward, first_solved,
                           wall, interrupted)
    data = summary.to_json()
    if failed:
        data["failed"] = True
    fileio.write_json(run_dir / "summary.json", data)
    return summary


# ---------------------------------------------------------------- trained agents


class Agent:
    """A trained run's target actor, ready to draw."""

    def __init__(self, run_dir: Path, config: TrainConfig, ddpg: DDPGAgent) -> None:
        self.run_dir, self.config, self.ddpg = run_dir, config, ddpg

    @property
    def obs_dim(self) -> int:
        return self.ddpg.obs_dim

    def make_env(self, **overrides: Any) -> Any:
        """A fresh environment configured as in training (``overrides`` replace fields)."""
        return make_env(dataclasses.replace(self.config, **overrides) if overrides else self.config)

    def rollout(self, env: Any = None, seed_strokes: np.ndarray | None = None,
                greedy: bool = True, seed: int | None = None) -> np.ndarray:
        """Draw one sketch (stroke-3, pixels, seed rows first) with the target actor.

        ``greedy=False`` adds the run's exploration noise (seeded by ``seed``).
        """
        own = env is None
        env = self.make_env() if own else env
        try:
            return self.episode(env, seed_strokes, greedy, seed).strokes
        finally:
            if own:
                env.close()

    def episode(self, env: Any, seed_strokes: np.ndarray | None = None, greedy: bool = True,
                seed: int | None = None) -> EpisodeResult:
        """Like :meth:`rollout` but returns the rewards too."""
        n = _obs_dim(env)
        if n != self.obs_dim:
            raise InputError(
                f"agent {str(self.run_dir)!r} was trained on observations of size "
                f"{self.obs_dim}, but this environment gives {n}"
            )
        if greedy:
            def policy(o: np.ndarray) -> np.ndarray:
                return self.ddpg.act(o, target=True)
        else:
            noise = make_noise(self.ddpg.config, np.random.default_rng(seed))

            def policy(o: np.ndarray) -> np.ndarray:
                return np.clip(self.ddpg.act(o, target=True) + noise(), -1, 1).astype(np.float32)
        return run_episode(env, policy, seed, seed_strokes)


def load_agent(run_dir: str | Path, device: str = "cpu") -> Agent:
    """The trained agent of ``run_dir`` (its latest checkpoint)."""
    from vinci_cli.device import resolve_device

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"run directory {str(run_dir)!r} does not exist")
    config = load_run_config(run_dir)
    data = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
    ck = _load_checkpoint(run_dir)
    ddpg = DDPGAgent(int(data["obs_dim"]), config.ddpg, seed=0, device=resolve_device(device))
    try:
        ddpg.load_state_tensors(ck.tensors, weights_only=True)
    except VinciError as exc:
        raise InputError(f"run directory {str(run_dir)!r}: {exc}") from None
    return Agent(run_dir, config, ddpg)


def random_policy(env: Any, rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray]:
    """Uniform random actions in the env's action space (the baseline of ``evaluate --random``)."""
    space = env.action_space
    return lambda _obs: rng.uniform(space.low, space.high).astype(np.float32)


__all__ = ["METRICS_COLUMNS", "Agent", "EpisodeStats", "PluginError", "TrainConfig",
           "TrainSummary", "load_agent", "load_run_config", "train"]
