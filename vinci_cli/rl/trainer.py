"""The DDPG training run: run directory, metrics, checkpoints, resume, evaluation.

A run directory holds::

    config.json        every resolved [env]/[ddpg]/[train] value and its source
    metrics.csv        one row per episode, appended and flushed as each episode ends
    summary.json       reward, episodes, final/best reward, best and last greedy evaluation
    reward_curve.png   final reward per episode (the paper's figures 7b/8b)
    sketch.svg/.png    the best greedy target actor's sketch (figures 7a/8a)
    checkpoint.json    trainer state (episode, steps, RNG states, best evaluation) → names
    checkpoint-N.safetensors   weights of actor, critic, targets and the Adam moments
    replay-N.npz       the replay buffer at that checkpoint
    best.safetensors   the networks of the best greedy evaluation (``load_agent`` default)
    .vinci-folder.json the folder's marker (kind ``train-run``), .vinci-lock its lock

``checkpoint.json`` is written last and atomically, so it always names complete files; with
the replay buffer saved beside the weights a resumed run is bit-identical to one that ran
straight through. :mod:`vinci_cli.folders` guards the folder: a new run needs a missing
or empty one, a resume one of its own kind; one writer at a time; a resume validates the
checkpoint, replay buffer and metrics before it changes any file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium
import numpy as np
import torch
from safetensors.torch import load, save

from vinci_cli import fileio, folders
from vinci_cli._register import ENV_ID
from vinci_cli.device import keep_freed_memory, resolve_device
from vinci_cli.errors import InputError, PluginError, VinciError
from vinci_cli.model.store import load_model
from vinci_cli.rl.config import RunConfig, load_run_config
from vinci_cli.rl.ddpg import ACTION_DIM, DDPGAgent
from vinci_cli.rl.noise import make_noise, noise_sigma_at, noise_sigmas
from vinci_cli.rl.replay import ReplayBuffer
from vinci_cli.seeding import derive_seed
from vinci_cli.sketch.render import write_sketches
from vinci_cli.sketch.strokes import stroke5_to_stroke3

METRICS_COLUMNS = ("episode", "steps", "final_reward", "mean_reward", "actor_loss",
                   "critic_loss", "wall_s", "eval_reward")
"""metrics.csv: one row per episode; ``eval_reward`` is filled on evaluation episodes."""
BEST_WEIGHTS = "best.safetensors"
"""The networks of the best greedy evaluation so far (SB3's ``best_model``)."""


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
    eval_reward: float | None = None
    """This episode's greedy evaluation (None when it had none)."""
    best_eval_reward: float | None = None
    """The best greedy evaluation so far (None before the first)."""


class TrainSummary(NamedTuple):
    """What ``train`` returns (and writes as summary.json)."""

    run_dir: Path
    reward: str
    episodes: int
    final_reward: float | None
    """The last training episode's final score (with exploration noise)."""
    best_reward: float | None
    """The best training episode's final score."""
    eval_reward: float | None
    """The best greedy evaluation of the target actor (the ``best`` checkpoint's)."""
    final_eval_reward: float | None
    """The greedy evaluation of the last target actor."""
    best_eval_episode: int | None
    episodes_to_threshold: int | None
    wall_s: float
    """Training time of the whole run, earlier calls of a resumed run included."""
    session_wall_s: float
    """Training time of this call alone."""
    updates: int
    interrupted: bool

    def to_json(self) -> dict[str, Any]:
        out = self._asdict()
        out.pop("run_dir")
        out["wall_s"], out["session_wall_s"] = round(self.wall_s, 3), round(self.session_wall_s, 3)
        return out


class EpisodeResult(NamedTuple):
    strokes: np.ndarray
    """stroke-3 in pixels."""
    final_reward: float
    mean_reward: float
    steps: int


# ---------------------------------------------------------------- environment glue


def make_env(config: RunConfig, **env_overrides: Any) -> Any:
    """``gymnasium.make("vinci/Sketch-v0", ...)`` for this configuration's ``[env]``.

    The registered time limit is the paper's 200 strokes; a run with another
    ``max_strokes`` gets its own limit, so the wrapper never cuts an episode short.
    """
    model = env_overrides.pop("model", None)
    if isinstance(model, str):
        env_overrides["model"], model = model, None
    # a loaded model object travels beside the config (which holds names only)
    env_cfg = config.env if not env_overrides else config.replace("env", **env_overrides).env
    return gymnasium.make(ENV_ID, disable_env_checker=True, config=env_cfg, model=model,
                          max_episode_steps=env_cfg.max_strokes)


def episode_strokes(env: Any) -> np.ndarray:
    """The env's current sketch as stroke-3 pixels (seed rows included)."""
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
    # matplotlib is heavy (0.5 s to import); only a finished run needs it
    import matplotlib

    matplotlib.use("Agg")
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
    strokes = strokes if len(strokes) else np.zeros((1, 3), np.float32)
    write_sketches(stem.with_suffix(".svg"), [strokes])
    write_sketches(stem.with_suffix(".png"), [strokes])


class _Checkpoint(NamedTuple):
    state: dict[str, Any]
    tensors: dict[str, torch.Tensor]


def _save_checkpoint(run_dir: Path, agent: DDPGAgent, state: dict[str, Any],
                     buffer: ReplayBuffer) -> None:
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
    meta = run_dir / "checkpoint.json"
    if not meta.exists():
        raise InputError(f"run directory {str(run_dir)!r}: no checkpoint.json (not a Vinci run?)")
    try:
        state = json.loads(meta.read_text(encoding="utf-8"))
        tensors = load((run_dir / state["weights"]).read_bytes())
    except Exception as exc:  # OSError, bad JSON, a missing key, safetensors' own errors
        raise InputError(f"run directory {str(run_dir)!r}: unreadable checkpoint "
                         f"({type(exc).__name__}: {exc})") from None
    return _Checkpoint(state, tensors)


def default_run_dir(config: RunConfig) -> Path:
    reward = config.env.reward if isinstance(config.env.reward, str) else "reward"
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in reward)[:40]
    return Path("runs") / f"train-{safe}-{time.strftime('%Y%m%d-%H%M%S')}"


def reward_name(config: RunConfig) -> str:
    r = config.env.reward
    return r if isinstance(r, str) else getattr(r, "__name__", repr(r))


# ---------------------------------------------------------------- training


def build_agent(config: RunConfig, obs_dim: int, device: torch.device) -> DDPGAgent:
    agent = DDPGAgent(obs_dim, config.ddpg, seed=derive_seed(config.train.seed, 1, 0),
                      device=device)
    if config.train.actor_init is not None:
        agent.init_actor_from(load_model(config.train.actor_init), config.env.max_offset)
    return agent


def train(config: RunConfig, run_dir: str | Path,
          progress_callback: Callable[[EpisodeStats], None] | None = None,
          resume: bool = False) -> TrainSummary:
    """Train DDPG for ``config.train.episodes`` episodes, writing the run directory as it goes.

    ``resume=True`` continues from ``run_dir``'s checkpoint. KeyboardInterrupt (Ctrl-C or
    raised by ``progress_callback``) saves a checkpoint and returns with ``interrupted=True``.
    Any error (e.g. a reward plugin's :class:`PluginError`) saves a checkpoint first and is
    re-raised, so the run directory keeps everything written so far.
    """
    run_dir = Path(run_dir)
    device = resolve_device(config.train.device)
    if config.train.threads is not None:
        torch.set_num_threads(config.train.threads)
    if device.type == "cpu":
        keep_freed_memory()
    env = make_env(config)
    option = "--resume" if resume else "--run-dir"
    try:
        # a new run marks its folder now; a resumed one once its checkpoint is validated
        with folders.writing(run_dir, folders.TRAIN_RUN, resume=resume, option=option,
                             marked=not resume):
            return _train(config, run_dir, env, device, progress_callback, resume)
    finally:
        env.close()


class _Best:
    """The best greedy evaluation so far and the episode it came at."""

    def __init__(self, reward: float | None = None, episode: int | None = None) -> None:
        self.reward = -math.inf if reward is None else float(reward)
        self.episode = episode

    def offer(self, run_dir: Path, agent: DDPGAgent, reward: float, episode: int) -> bool:
        """Keep ``agent`` as the best when ``reward`` beats the best so far (strictly, as
        SB3's EvalCallback: the earliest of equal evaluations stays)."""
        if not reward > self.reward:
            return False
        self.reward, self.episode = reward, episode
        fileio.write_bytes(run_dir / BEST_WEIGHTS, save(agent.weight_tensors()))
        return True


def evaluate_greedy(env: Any, agent: DDPGAgent, config: RunConfig) -> list[EpisodeResult]:
    """``eval_episodes`` episodes of the target actor without noise (fixed reset seeds)."""
    return [run_episode(env, lambda o: agent.act(o, target=True),
                        derive_seed(config.train.seed, 5, i),
                        config.train.episode_seed_strokes(i))
            for i in range(config.train.eval_episodes)]


def _train(config: RunConfig, run_dir: Path, env: Any, device: torch.device,
           progress_callback: Callable[[EpisodeStats], None] | None,
           resume: bool) -> TrainSummary:
    obs_dim = _obs_dim(env)
    agent = build_agent(config, obs_dim, device)
    tc = config.train
    buffer = ReplayBuffer(min(tc.buffer_size, tc.episodes * config.env.max_strokes), obs_dim,
                          ACTION_DIM, np.random.default_rng(derive_seed(tc.seed, 2, 0)),
                          tc.batch_size)
    noise_rng = np.random.default_rng(derive_seed(tc.seed, 3, 0))
    noise = make_noise(config.ddpg, noise_rng)
    metrics_path = run_dir / "metrics.csv"
    start_episode, total_steps, best_final, wall0 = 0, 0, -math.inf, 0.0
    best = _Best()
    if resume:  # validate everything first: a resume that fails changes no file
        ck = _load_checkpoint(run_dir)
        bad = next((k for k, t in ck.tensors.items()
                    if t.is_floating_point() and not bool(torch.isfinite(t).all())), None)
        if bad is not None:
            raise InputError(f"--resume {str(run_dir)!r}: the checkpoint's tensor {bad} holds "
                             "NaN or infinite values; the run cannot continue from it")
        try:
            agent.load_state_tensors(ck.tensors)
        except VinciError as exc:
            raise InputError(f"--resume {str(run_dir)!r}: {exc}") from None
        st = ck.state
        try:
            start_episode, total_steps = int(st["episode"]), int(st["total_steps"])
            best_final = (float(st["best_reward"]) if st.get("best_reward") is not None
                          else -math.inf)
            best = _Best(st.get("best_eval_reward"), st.get("best_eval_episode"))
            wall0, agent.updates = float(st.get("wall_s", 0.0)), int(st.get("updates", 0))
            buffer.rng.bit_generator.state = st["rng"]["replay"]
            noise_rng.bit_generator.state = st["rng"]["noise"]
            replay = run_dir / st["replay"]
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(f"--resume {str(run_dir)!r}: checkpoint.json is damaged "
                             f"({type(exc).__name__}: {exc})") from None
        try:
            with np.load(replay) as arrays:
                buffer.load_state_arrays(dict(arrays))
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"run directory {str(run_dir)!r}: unreadable replay buffer "
                             f"({exc})") from None
        rows = read_metrics(metrics_path)[:start_episode]
        try:
            rewards = [float(r["final_reward"]) for r in rows]
        except (KeyError, TypeError, ValueError):
            raise InputError(f"--resume {str(run_dir)!r}: metrics.csv is damaged") from None
        folders.mark(run_dir, folders.TRAIN_RUN)  # a folder of an earlier Vinci gets one
        _write_metrics(metrics_path, rows)  # drop rows after the checkpoint
    else:
        _write_metrics(metrics_path, [])
        rewards = []
    # the thread count changes float summation order, so a run records the one it used
    fileio.write_json(run_dir / "config.json", {**config.to_dict(), "obs_dim": obs_dim,
                                                "device": str(device),
                                                "threads_used": torch.get_num_threads()})

    def state(episode: int) -> dict[str, Any]:
        return {"episode": episode, "total_steps": total_steps, "updates": agent.updates,
                "best_reward": best_final if math.isfinite(best_final) else None,
                "best_eval_reward": best.reward if math.isfinite(best.reward) else None,
                "best_eval_episode": best.episode,
                "wall_s": wall0 + time.perf_counter() - t_start,
                "rng": {"replay": buffer.rng.bit_generator.state,
                        "noise": noise_rng.bit_generator.state}}

    t_start = time.perf_counter()
    episode = start_episode
    interrupted = False
    first_solved = next((i + 1 for i, r in enumerate(rewards) if r >= tc.threshold), None)
    losses: list[tuple[float, float]] = []

    def on_step(obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool) -> None:
        nonlocal total_steps
        buffer.add(obs, action, reward, next_obs, terminated)
        total_steps += 1
        if (total_steps >= tc.learning_starts and len(buffer) >= tc.batch_size
                and total_steps % tc.train_freq == 0):
            for _ in range(tc.gradient_steps):
                losses.append(agent.update(buffer.sample()))

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.clip(agent.act(obs) + noise(), -1.0, 1.0).astype(np.float32)

    last_eval: float | None = None
    try:
        with metrics_path.open("a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            while episode < tc.episodes:
                t_ep = time.perf_counter()
                noise.reset()
                noise.sigma = noise_sigmas(config.ddpg,
                                           noise_sigma_at(config.ddpg, episode, tc.episodes))
                losses.clear()
                res = run_episode(env, policy, derive_seed(tc.seed, 4, episode),
                                  tc.episode_seed_strokes(episode), on_step=on_step)
                episode += 1
                rewards.append(res.final_reward)
                best_final = max(best_final, res.final_reward)
                if first_solved is None and res.final_reward >= tc.threshold:
                    first_solved = episode
                eval_reward = None
                # evaluations use their own reset seeds and no training RNG, so a run with
                # them is the same run as one without
                if episode % tc.eval_every == 0 or episode == tc.episodes:
                    evals = evaluate_greedy(env, agent, config)
                    eval_reward = last_eval = float(np.mean([e.final_reward for e in evals]))
                    best.offer(run_dir, agent, eval_reward, episode)
                a_l = float(np.mean([x[0] for x in losses])) if losses else math.nan
                c_l = float(np.mean([x[1] for x in losses])) if losses else math.nan
                wall = time.perf_counter() - t_ep
                writer.writerow([episode, res.steps, _fmt(res.final_reward),
                                 _fmt(res.mean_reward), _fmt(a_l), _fmt(c_l), f"{wall:.3f}",
                                 _fmt(eval_reward)])
                fh.flush()
                os.fsync(fh.fileno())
                if episode % tc.checkpoint_every == 0 and episode < tc.episodes:
                    _save_checkpoint(run_dir, agent, state(episode), buffer)
                if progress_callback is not None:
                    progress_callback(EpisodeStats(episode, res.steps, res.final_reward,
                                                   res.mean_reward, a_l, c_l, wall, best_final,
                                                   tc.episodes, eval_reward,
                                                   best.reward if math.isfinite(best.reward)
                                                   else None))
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:
        _save_checkpoint(run_dir, agent, state(episode), buffer)
        _write_summary(run_dir, config, rewards, best_final, best, None, first_solved,
                       wall0, time.perf_counter() - t_start, agent.updates, failed=True)
        raise
    _save_checkpoint(run_dir, agent, state(episode), buffer)
    final_eval = None
    if not interrupted:
        final_eval = last_eval
        best_agent = load_agent(run_dir, device=str(device), agent_config=(config, obs_dim))
        evals = evaluate_greedy(env, best_agent.ddpg, config)
        save_sketch(run_dir / "sketch", evals[0].strokes)
        plot_reward_curve(run_dir / "reward_curve.png", rewards,
                          f"DDPG on {reward_name(config)} (seed {tc.seed})")
    return _write_summary(run_dir, config, rewards, best_final, best, final_eval, first_solved,
                          wall0, time.perf_counter() - t_start, agent.updates, interrupted)


def _write_summary(run_dir: Path, config: RunConfig, rewards: list[float], best_final: float,
                   best: _Best, final_eval: float | None, first_solved: int | None,
                   wall_before: float, wall_now: float, updates: int,
                   interrupted: bool = False, failed: bool = False) -> TrainSummary:
    eval_reward = best.reward if math.isfinite(best.reward) else None
    summary = TrainSummary(run_dir, reward_name(config), len(rewards),
                           rewards[-1] if rewards else None,
                           best_final if math.isfinite(best_final) else None,
                           eval_reward, final_eval, best.episode, first_solved,
                           wall_before + wall_now, wall_now, updates, interrupted)
    data = summary.to_json()
    if failed:
        data["failed"] = True
    fileio.write_json(run_dir / "summary.json", data)
    return summary


# ---------------------------------------------------------------- trained agents


class Agent:
    """A trained run's target actor, ready to draw."""

    def __init__(self, run_dir: Path, config: RunConfig, ddpg: DDPGAgent,
                 checkpoint: str = "best") -> None:
        self.run_dir, self.config, self.ddpg = run_dir, config, ddpg
        self.checkpoint = checkpoint
        """``best`` (the best greedy evaluation) or ``last`` (the run's latest checkpoint)."""

    @property
    def obs_dim(self) -> int:
        return self.ddpg.obs_dim

    def make_env(self, **env_overrides: Any) -> Any:
        """A fresh environment configured as in training (``env_overrides`` replace
        ``[env]`` fields, e.g. ``encoder=...``, ``model=...``)."""
        return make_env(self.config, **env_overrides)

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


def load_agent(run_dir: str | Path, device: str = "cpu", checkpoint: str = "best",
               agent_config: tuple[RunConfig, int] | None = None,
               trust: bool = False) -> Agent:
    """The trained agent of ``run_dir``: its ``best`` greedy evaluation (falling back to the
    latest checkpoint when the run has none yet) or its ``last`` checkpoint.

    ``trust`` (``--trust-run``) lets the run's config.json name a reward by ``module:attr``
    or ``file.py:attr``; without it only registered rewards load (:func:`load_run_config`).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"run directory {str(run_dir)!r} does not exist")
    if checkpoint not in ("best", "last"):
        raise InputError(f"--checkpoint {checkpoint!r}: use best or last")
    if agent_config is None:
        config = load_run_config(run_dir, trust=trust)
        try:
            data = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
            obs_dim = int(data["obs_dim"])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"run directory {str(run_dir)!r}: config.json has no "
                             "obs_dim (not a training run)") from None
    else:
        config, obs_dim = agent_config
    best = run_dir / BEST_WEIGHTS
    if checkpoint == "best" and best.is_file():
        try:
            tensors = load(best.read_bytes())
        except Exception as exc:  # safetensors raises its own error types
            raise InputError(f"{str(best)!r}: unreadable weights ({exc})") from None
        used = "best"
    else:
        tensors, used = _load_checkpoint(run_dir).tensors, "last"
    ddpg = DDPGAgent(obs_dim, config.ddpg, seed=0, device=resolve_device(device))
    try:
        ddpg.load_state_tensors(tensors, weights_only=True)
    except VinciError as exc:
        raise InputError(f"run directory {str(run_dir)!r}: {exc}") from None
    return Agent(run_dir, config, ddpg, used)


def random_policy(env: Any, rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray]:
    """Uniform random actions in the env's action space (the baseline of ``evaluate --random``)."""
    space = env.action_space
    return lambda _obs: rng.uniform(space.low, space.high).astype(np.float32)


__all__ = ["METRICS_COLUMNS", "Agent", "EpisodeStats", "PluginError", "RunConfig",
           "TrainSummary", "load_agent", "load_run_config", "train"]
