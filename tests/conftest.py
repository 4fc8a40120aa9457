"""Shared fixtures: the ../shared reference material and a CLI runner."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("VINCI_SHARED", ROOT.parent / "shared"))
SHARED_MODELS = SHARED / "models" / "sketch-rnn-js"
SHARED_DATA = SHARED / "data" / "sketch-rnn"

# a tiny, fast run configuration for CLI tests (no encoder model, a 16-unit LSTM)
TINY_TOML = """
[env]
max_strokes = 10
encoder = "none"
[ddpg]
dec_rnn_size = 16
num_mixture = 3
[train]
threads = 1
checkpoint_every = 1
batch_size = 8
learning_starts = 8
"""

requires_shared = pytest.mark.skipif(
    not SHARED_MODELS.is_dir() or not SHARED_DATA.is_dir(),
    reason=f"needs the shared models and data sets at {SHARED} (absent here)",
)


@pytest.fixture
def shared_models() -> Path:
    if not SHARED_MODELS.is_dir():
        pytest.skip(f"needs the shared Sketch-RNN models at {SHARED_MODELS} (absent here)")
    return SHARED_MODELS


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"needs the shared stroke data sets at {SHARED_DATA} (absent here)")
    return SHARED_DATA


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One torch thread per test: on a 2-core machine more threads only contend, and the
    thread count changes float summation order (so results repeat exactly)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Every test gets its own empty model store, never the user's."""
    monkeypatch.setenv("VINCI_HOME", str(tmp_path_factory.mktemp("vinci_home")))


@pytest.fixture(autouse=True)
def _quiet_machine(monkeypatch: pytest.MonkeyPatch):
    """The busy-CPU note of ``vinci train`` depends on the load average; tests that count
    stderr lines must not see it because other jobs share the machine."""
    from vinci_cli.rl import config

    monkeypatch.setattr(config, "_busy", lambda: False)
