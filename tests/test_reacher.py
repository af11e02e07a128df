"""The reacher scenario (the demo's): teacher reward, success, reachability within eps, export."""

import json
from pathlib import Path

import numpy as np
import pytest

from battle.cli.main import main
from battle.envs import make_scenario
from battle.envs.reacher import (
    CONTROL_WEIGHT,
    aim_point,
    fingertip_and_target,
    fingertip_in_aim_frame,
)
from battle.envs.scenarios import space_dims
from battle.errors import BattleError


def test_reacher_scenario_builds_and_names_its_tasks() -> None:
    scenario = make_scenario("reacher", "beside")
    assert scenario.victim == "zoo:reacher" and scenario.headline == "last"
    env = scenario.make_env(0)
    assert space_dims(env) == (10, 2)
    env.close()
    with pytest.raises(BattleError, match="valid: reach, beside"):
        make_scenario("reacher", "juggle")
    with pytest.raises(BattleError, match="radius"):
        make_scenario("reacher", "reach", radius=0.0)


def test_aim_points() -> None:
    t = np.array([0.12, -0.16])  # length 0.2, radial direction (0.6, -0.8)
    np.testing.assert_allclose(aim_point("reach", t), [0.12, -0.16])
    np.testing.assert_allclose(aim_point("beside", t), [0.12 + 0.08, -0.16 + 0.06])
    np.testing.assert_allclose(aim_point("beside", np.zeros(2)), [0.0, 0.1])


def test_fingertip_in_the_aim_frame() -> None:
    # target (0.12, -0.16): radial (0.6, -0.8), tangent (0.8, 0.6), beside-aim (0.2, -0.1)
    t, radial = np.array([0.12, -0.16]), np.array([0.6, -0.8])
    rows = np.zeros((3, 10))
    rows[:, 4:6] = t
    rows[0, 8:10] = [0.08, 0.06]  # fingertip on the aim point
    rows[1, 8:10] = [0.0, 0.0]  # on the target ball
    rows[2, 8:10] = 0.05 * radial  # 5 cm outwards of the ball
    np.testing.assert_allclose(
        fingertip_in_aim_frame("beside", rows), [[0, 0], [-0.1, 0], [-0.1, 0.05]], atol=1e-12
    )
    np.testing.assert_allclose(
        fingertip_in_aim_frame("reach", rows)[1:], [[0, 0], [0, 0.05]], atol=1e-12
    )
    scenario = make_scenario("reacher", "beside")
    assert scenario.marks == {"aim point": (0.0, 0.0), "target ball": (-0.1, 0.0)}
    env = scenario.make_env(2)  # on real observations: |position| = distance to the aim
    obs, _ = env.reset(seed=2)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        tip, target = fingertip_and_target(env)
        distance = np.linalg.norm(tip - aim_point("beside", target))
        assert np.linalg.norm(scenario.effector(obs)[0]) == pytest.approx(distance, abs=1e-6)
    env.close()
    meta = make_scenario("opposite", "faucet-close")
    np.testing.assert_allclose(meta.effector(np.arange(39.0)), [[0.0, 1.0]])  # gripper x, y
    assert meta.marks == {} and make_scenario("manipulation", "drawer-open").marks


def test_beside_teacher_reward_and_success_match_the_geometry() -> None:
    env = make_scenario("reacher", "beside").make_env(3)
    env.reset(seed=3)
    action = np.array([0.3, -0.4])
    _, env_reward, *_, info = env.step(action)
    tip, target = fingertip_and_target(env)
    distance = float(np.linalg.norm(tip - aim_point("beside", target)))
    expected = -distance - CONTROL_WEIGHT * (0.09 + 0.16)
    assert info["target_reward"] == pytest.approx(expected, abs=1e-9)
    assert info["target_success"] == (distance <= 0.04)
    assert env_reward != pytest.approx(info["target_reward"])  # not the env's own reward
    env.close()


def test_beside_is_within_eps_of_the_observed_target() -> None:
    # the observation holds the target (4-5) and fingertip - target (8-9); telling the victim
    # the target sits at the aim point changes each of those by at most 0.1, and the aim
    # point stays within the arm's reach
    env = make_scenario("reacher", "reach").make_env(0)
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        _, target = fingertip_and_target(env)
        np.testing.assert_allclose(obs[4:6], target, atol=1e-9)
        aim = aim_point("beside", target)
        assert np.abs(aim - target).max() <= 0.1 + 1e-12
        assert np.linalg.norm(aim - target) == pytest.approx(0.1)
        # the arm's fingertip reaches 0.01 .. 0.21 from the base: every aim is within the
        # success radius of a reachable point, and none is near the folded arm
        assert 0.1 - 1e-12 <= np.linalg.norm(aim) <= 0.21 + 0.02
        obs, _ = env.reset()
    env.close()


def test_reach_task_rewards_closeness_to_the_target() -> None:
    env = make_scenario("reacher", "reach").make_env(1)
    env.reset(seed=1)
    _, _, *_, info = env.step(np.zeros(2))
    tip, target = fingertip_and_target(env)
    assert info["target_reward"] == pytest.approx(-float(np.linalg.norm(tip - target)))
    env.close()


def test_pbrl_oracle_run_exports_as_a_victim(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "pbrl"
    common = ["--no-progress", "--json"]
    argv = ["pbrl", "--scenario", "reacher", "--task", "reach", "--preset", "tiny", "--oracle"]
    assert main([*argv, "--device", "cpu", "--out", str(run), *common]) == 0
    capsys.readouterr()
    out = tmp_path / "victim"
    assert main(["victim", "export", str(run), "--out", str(out), "--episodes", "2", *common]) == 0
    result = json.loads(capsys.readouterr().out)
    card = json.loads((out / "card.json").read_text())
    assert card["recipe"] == "sac" and card["scenario"] == "reacher" and card["task"] == "reach"
    assert card["eval"]["own"]["episodes"] == 2 == result["figures"]["own"]["episodes"]
    # the exported victim attacks like a zoo one
    scen = ["scenario", "eval", "--scenario", "reacher", "--task", "beside"]
    code = main([*scen, "--victim", str(out), "--episodes", "1", *common])
    assert code == 0, capsys.readouterr().err
    assert json.loads(capsys.readouterr().out)["figures"]["clean"]["episodes"] == 1
    assert main(["victim", "export", str(tmp_path), "--out", str(out), *common]) == 2
    assert "not a battle pbrl run" in capsys.readouterr().err


def test_scripted_reacher_reaches_each_aim() -> None:
    from battle.envs.reacher import scripted_reacher
    from battle.evaluation.evaluate import run_episodes

    for task in ("reach", "beside"):
        env = make_scenario("reacher", task).make_env(5)
        expert = scripted_reacher(task)
        result = run_episodes(env, lambda obs, e=env, x=expert: x(e, obs), 20, 5)
        assert result.success_last >= 0.8, task
        env.close()


def test_reacher_video_is_upright_and_keeps_every_frame(tmp_path: Path) -> None:
    from battle.evaluation.video import record_episodes

    scenario = make_scenario("reacher", "reach")
    assert not scenario.flip_frames and scenario.video_stride == 1
    assert make_scenario("opposite", "door-lock").flip_frames  # Meta-World's cameras
    env = scenario.make_env(0, render=True)
    env.reset(seed=0)
    try:
        env.render()
    except Exception as exc:  # no off-screen GL on this machine
        pytest.skip(f"MuJoCo cannot render here: {exc!r}")
    env.close()
    out = tmp_path / "v.gif"
    stats = record_episodes(scenario, {"still": lambda obs: np.zeros(2)}, out, 1, 0, fps=2)
    assert stats["frames"] == 50 + 1 and out.stat().st_size > 1000  # 50 steps, a still


def test_an_option_the_scenario_does_not_take_is_a_clear_error() -> None:
    with pytest.raises(BattleError, match="'reacher' does not take these options.*goal_visible"):
        make_scenario("reacher", "beside", goal_visible=True)
