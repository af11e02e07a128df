"""Environments and scenarios: Meta-World tasks, target behaviours, the scenario registry."""

from battle.envs import locomotion as _locomotion  # noqa: F401 (registers "locomotion")
from battle.envs.metaworld import (
    OPPOSITE,
    PAPER_TASKS,
    TASKS,
    all_tasks,
    make_metaworld_env,
    register_opposite,
    task_success,
)
from battle.envs.scenarios import (
    Scenario,
    available_scenarios,
    make_scenario,
    register_scenario,
)

__all__ = [
    "OPPOSITE",
    "PAPER_TASKS",
    "TASKS",
    "Scenario",
    "all_tasks",
    "available_scenarios",
    "make_metaworld_env",
    "make_scenario",
    "register_opposite",
    "register_scenario",
    "task_success",
]
