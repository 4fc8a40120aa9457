"""Rewards: the plugin registry (entry-point group ``vinci.rewards``), the read-only
:class:`Sketch` a reward sees, and the paper's built-in rewards (``builtin``)."""

from __future__ import annotations

from vinci_cli.rewards.registry import (
    GROUP,
    OptionSpec,
    Reward,
    RewardInfo,
    check_value,
    factory_options,
    list_rewards,
    load_reward,
    reward_info,
    reward_names,
)
from vinci_cli.sketch.view import Sketch, StrokeLog

__all__ = [
    "GROUP",
    "OptionSpec",
    "Reward",
    "RewardInfo",
    "Sketch",
    "StrokeLog",
    "check_value",
    "factory_options",
    "list_rewards",
    "load_reward",
    "reward_info",
    "reward_names",
]
