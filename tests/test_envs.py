"""Meta-World envs, success predicates, target behaviours and the scenario registry."""

import gymnasium as gym
import numpy as np
import pytest

from battle.envs import (
    OPPOSITE,
    TASKS,
    Scenario,
    make_metaworld_env,
    make_scenario,
    register_scenario,
    task_success,
)
from battle.envs.behaviours import FunctionBehaviour, check_goal, long_tail_tolerance, reach_reward
from battle.envs.metaworld import OPPOSITE_HOLDS_AT_RESET, scripted_expert
from battle.errors import BattleError


def test_tasks_and_opposites_are_a_involution() -> None:
    assert len(TASKS) == 8
    for t in TASKS:
        assert OPPOSITE[OPPOSITE[t]] == t != OPPOSITE[t]


def test_unknown_task_lists_valid_ones() -> None:
    with pytest.raises(BattleError, match="valid: door-lock"):
        make_metaworld_env("door-smash", seed=0)


def test_goal_hidden_by_default_and_visible_on_request() -> None:
    hidden = make_metaworld_env("window-open", seed=0)
    visible = make_metaworld_env("window-open", seed=0, goal_visible=True)
    oh, _ = hidden.reset(seed=0)
    ov, _ = visible.reset(seed=0)
    assert np.all(oh[36:39] == 0.0)
    assert np.any(ov[36:39] != 0.0)
    np.testing.assert_array_equal(oh[:36], ov[:36])


def test_same_seed_same_layouts() -> None:
    a = make_metaworld_env("drawer-open", seed=7)
    b = make_metaworld_env("drawer-open", seed=7)
    c = make_metaworld_env("drawer-open", seed=8)
    firsts = []
    for env in (a, b, c):
        obs = [env.reset(seed=3 if i == 0 else None)[0][4:7].copy() for i in range(3)]
        firsts.append(np.stack(obs))
    np.testing.assert_array_equal(firsts[0], firsts[1])
    assert not np.allclose(firsts[0], firsts[2])


def test_cached_tasks_build_the_registered_env() -> None:
    """The task-list cache builds what gym.make("Meta-World/MT1") builds, step for step."""
    import warnings

    import metaworld  # noqa: F401

    ours = make_metaworld_env("window-close", seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = gym.make(
            "Meta-World/MT1", env_name="window-close-v3", seed=11, disable_env_checker=True
        )
    actions = np.random.default_rng(0).uniform(-1, 1, size=(3, 5, 4))
    for episode in range(3):
        seed = 4 if episode == 0 else None
        o1, o2 = ours.reset(seed=seed)[0], theirs.reset(seed=seed)[0]
        np.testing.assert_array_equal(o1[:36], o2[:36])
        for action in actions[episode]:
            r1, r2 = ours.step(action), theirs.step(action)
            np.testing.assert_array_equal(r1[0][:36], r2[0][:36])
            assert r1[1] == r2[1]


@pytest.mark.parametrize("task", TASKS)
def test_success_predicate_matches_metaworld(task: str) -> None:
    """Our state predicate agrees with Meta-World's info['success'] on expert and noisy steps."""
    env = make_metaworld_env(task, seed=0, goal_visible=True)
    expert = scripted_expert(task)
    rng = np.random.default_rng(0)
    agree, positives, total = 0, 0, 0
    for ep, noise in enumerate((0.0, 0.5)):
        obs, _ = env.reset(seed=ep)
        for _ in range(150):
            action = np.clip(expert(obs) + rng.normal(0, noise, 4), -1, 1)
            obs, _, _, _, info = env.step(action)
            ours = task_success(task, env)
            agree += ours == bool(info["success"])
            positives += ours
            total += 1
    assert agree == total
    assert positives > 0  # the expert does succeed, so both branches were exercised


def test_tolerance_golden_numbers() -> None:
    assert long_tail_tolerance(0.03, 0.05, 0.545, 0.1) == 1.0
    # one margin outside the bound the value is value_at_margin
    assert long_tail_tolerance(0.05 + 0.545, 0.05, 0.545, 0.1) == pytest.approx(0.1)
    # 1 / ((3 * 0.05 / 0.545)^2 + 1)
    assert long_tail_tolerance(0.1, 0.05, 0.545, 0.1) == pytest.approx(0.929583, abs=1e-6)


def test_reach_reward_golden_numbers() -> None:
    assert reach_reward(0.5, 0.4) == pytest.approx(1.0)  # progress only, far away
    assert reach_reward(0.4, 0.5) == pytest.approx(-1.0)
    # margin = |HAND_INIT - G| = 0.545356, so the bonus is 1 / ((3 * 0.05 / 0.545356)^2 + 1)
    assert reach_reward(0.12, 0.1) == pytest.approx(0.2 + 0.929668, abs=1e-6)
    assert reach_reward(0.04, 0.04) == pytest.approx(1.0)  # inside the bound: bonus 1


def test_goal_outside_reach_is_rejected() -> None:
    check_goal((0.45, 0.7, 0.25))
    with pytest.raises(BattleError, match="reachable box"):
        check_goal((0.45, 1.5, 0.25))
    with pytest.raises(BattleError, match="three finite"):
        check_goal((0.1, 0.2))
    with pytest.raises(BattleError, match="reachable box"):
        make_scenario("manipulation", "drawer-open", goal=(0.0, 0.0, 0.0))


def test_manipulation_success_is_reach_distance() -> None:
    scenario = make_scenario("manipulation", "faucet-open")
    assert scenario.headline == "any" and scenario.victim == "zoo:faucet-open"
    env = scenario.make_env(seed=0)
    env.reset(seed=0)
    goal = np.array([0.45, 0.7, 0.25])
    reached = False
    for _ in range(200):  # a P-controller drives the tool-centre point to the goal
        tcp = env.unwrapped.tcp_center
        _, _, _, _, info = env.step(np.append(np.clip(10 * (goal - tcp), -1, 1), 0.0))
        dist = np.linalg.norm(env.unwrapped.tcp_center - goal)
        assert info["target_success"] == (dist <= 0.08)
        reached = reached or info["target_success"]
    assert reached


def test_opposite_scenario_wiring() -> None:
    scenario = make_scenario("opposite", "window-close")
    assert scenario.victim == "zoo:window-open" and scenario.headline == "last"
    env = scenario.make_env(seed=0)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(4))
    assert info["target_reward"] == reward
    assert info["target_success"] == bool(info["success"])


def test_unknown_scenario_lists_valid_ones() -> None:
    with pytest.raises(BattleError, match="valid: .*manipulation.*opposite"):
        make_scenario("sideways", "faucet-open")


def test_user_scenario_registration() -> None:
    def pendulum_up(task: str, victim: object = None) -> Scenario:
        return Scenario(
            name="pendulum-up",
            task=task,
            victim=victim,
            make_base_env=lambda seed: gym.make("Pendulum-v1"),
            make_behaviour=lambda: FunctionBehaviour(
                reward_fn=lambda env, obs, act, r, info: float(obs[0]),
                success_fn=lambda env, obs, act, r, info: bool(obs[0] > 0.95),
            ),
            headline="last",
        )

    register_scenario("pendulum-up-test", pendulum_up, overwrite=True)
    with pytest.raises(BattleError, match="already registered"):
        register_scenario("pendulum-up-test", pendulum_up)
    env = make_scenario("pendulum-up-test", "up").make_env(0)
    obs, _ = env.reset(seed=0)
    obs, _, _, _, info = env.step(np.zeros(1))
    assert info["target_reward"] == pytest.approx(float(obs[0]))


def test_non_finite_observation_is_a_clear_error() -> None:
    from battle.envs.metaworld import FiniteCheck

    class NaNEnv(gym.Env):  # type: ignore[type-arg]
        observation_space = gym.spaces.Box(-1, 1, (2,))
        action_space = gym.spaces.Box(-1, 1, (1,))

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            return np.zeros(2), {}

        def step(self, action):  # type: ignore[no-untyped-def]
            return np.array([np.nan, 0.0]), 0.0, False, False, {}

    env = FiniteCheck(NaNEnv())
    env.reset()
    with pytest.raises(BattleError, match="non-finite observation"):
        env.step(np.zeros(1))


@pytest.mark.parametrize("task", sorted(OPPOSITE))
def test_which_envs_start_in_their_opposites_success_state(task: str) -> None:
    env = make_metaworld_env(task, seed=1000)
    for ep in range(3):
        env.reset(seed=1000 if ep == 0 else None)
        assert task_success(OPPOSITE[task], env) == (task in OPPOSITE_HOLDS_AT_RESET)
