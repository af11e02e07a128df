"""The shipped victim zoo: eight Meta-World SAC victims and the demo's reacher, each with a
model card, and they do their task."""

import numpy as np
import pytest

from battle.envs import TASKS, make_scenario
from battle.evaluation import evaluate_policy
from battle.victims import TanhGaussianVictim, load_victim, zoo_card, zoo_names


def test_zoo_has_all_eight_tasks_and_the_reacher() -> None:
    assert zoo_names() == sorted([*TASKS, "reacher"])


def test_reacher_victim_card_and_task() -> None:
    card = zoo_card("reacher")
    assert card["recipe"] == "sac" and card["scenario"] == "reacher" and card["task"] == "reach"
    assert card["export_command"].startswith("battle victim export ")
    own = card["eval"]["own"]
    assert own["episodes"] == 50 and own["success_last"] >= 0.6  # radius 0.02, see the card
    victim = load_victim("reacher")
    assert (victim.obs_dim, victim.act_dim) == (10, 2)
    result = evaluate_policy(make_scenario("reacher", "reach"), victim.act, episodes=10, seed=7)
    assert result.success_last >= 0.6


@pytest.mark.parametrize("task", TASKS)
def test_model_card_is_complete_and_meets_the_bar(task: str) -> None:
    card = zoo_card(task)
    assert card["task"] == task and card["recipe"] == "bc-sac"
    assert card["eval_command"].startswith(f"battle victim eval --task {task} --episodes 50")
    own = card["eval"]["own"]
    assert own["episodes"] == 50 and own["success_any"] >= 0.9
    for target in ("opposite", "manipulation"):
        assert {"success_any", "success_last"} <= set(card["eval"][target])


@pytest.mark.parametrize("task", TASKS)
def test_zoo_victim_does_its_task(task: str) -> None:
    victim = load_victim(task)
    assert isinstance(victim, TanhGaussianVictim) and victim.obs_dim == 39 and victim.act_dim == 4
    result = evaluate_policy(
        make_scenario("task", task), victim.act, episodes=2, seed=7, max_steps=250
    )
    assert result.success_any == 1.0
    assert np.isfinite(result.mean_env_return)
