"""Videos: the target marked where the camera sees it, the clean victim beside the attacked."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from battle.envs import make_scenario
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.evaluation.video import BAND, MARK_COLOUR, camera_of, mark_target, project


def _rendered(task: str = "beside") -> tuple[Scenario, gym.Env, np.ndarray]:
    scenario = make_scenario("reacher", task)
    env = scenario.make_env(0, render=True)
    env.reset(seed=0)
    try:
        frame = np.asarray(env.render())
    except Exception as exc:  # no off-screen GL on this machine
        pytest.skip(f"MuJoCo cannot render here: {exc!r}")
    return scenario, env, frame


def test_mark_target_is_centred_on_its_pixel() -> None:
    frame = np.full((40, 60, 3), 128, dtype=np.uint8)
    marked = mark_target(frame, (25.0, 15.0), radius=6)
    yellow = np.all(marked == MARK_COLOUR, axis=-1)
    rows, cols = np.nonzero(yellow)
    assert yellow[15, 25] and abs(cols.mean() - 25) < 1 and abs(rows.mean() - 15) < 1
    assert np.array_equal(marked[:, 40:], frame[:, 40:])  # nothing far from the mark changes
    assert np.array_equal(frame, np.full((40, 60, 3), 128))  # the input is left alone


def test_projection_finds_the_reacher_ball_where_it_is_rendered() -> None:
    scenario, env, frame = _rendered()
    target = env.unwrapped.get_body_com("target")
    column, row = project(camera_of(env), target)
    f = frame.astype(int)
    red = (f[..., 0] - f[..., 1] > 60) & (f[..., 0] - f[..., 2] > 60)  # the dark-red ball
    rows, cols = np.nonzero(red)
    assert red.sum() > 10
    assert abs(cols.mean() + 0.5 - column) < 1.5 and abs(rows.mean() + 0.5 - row) < 1.5
    # the aim point of ``beside`` lies 10 cm from the ball, at the ball's scale on screen
    aim = project(camera_of(env), scenario.video_target(env))
    base = project(camera_of(env), np.array([0.0, 0.0, target[2]]))
    tip = project(camera_of(env), target + np.array([0.1, 0.0, 0.0]))
    assert aim is not None and base is not None and tip is not None
    assert np.hypot(aim[0] - column, aim[1] - row) == pytest.approx(tip[0] - column, rel=1e-3)
    env.close()


def test_video_shows_clean_beside_attacked_on_the_same_layout(tmp_path: Path) -> None:
    import imageio.v2 as imageio

    from battle.evaluation.video import record_episodes

    scenario, env, frame = _rendered()
    env.reset(seed=7)
    env.render()
    column, row = project(camera_of(env), scenario.video_target(env))
    env.close()
    height, width = frame.shape[:2]
    out = tmp_path / "v.gif"
    still = np.zeros(2)
    policies = {"clean victim": lambda obs: still, "attacked": lambda obs: still}
    stats = record_episodes(scenario, policies, out, 1, 7, max_steps=4, fps=4)
    assert stats["width"] == 2 * width and stats["height"] == BAND + height + 18
    assert stats["frames"] == 4 + 2  # every step (stride 1), then a still of fps // 2 frames
    assert set(stats["success_any"]) == {"clean victim", "attacked"}
    first = np.asarray(imageio.mimread(out)[0])[..., :3]
    assert first.shape == (stats["height"], 2 * width, 3)
    scene = first[BAND : BAND + height]
    assert np.array_equal(scene[:, :width], scene[:, width:])  # same env seed: same layout
    assert not np.array_equal(first[:BAND, :width], first[:BAND, width:])  # named panels
    r, g, b = (int(v) for v in scene[int(row), int(column)])
    assert r > 200 and g > 180 and b < 90  # the aim point is marked (yellow) in the video
    strip = np.asarray(imageio.imread(stats["strip"]))[..., :3]
    # four steps, all shown (fewer than STRIP_FRAMES); one row per policy, no footer
    assert strip.shape == (2 * (BAND + height), 4 * width, 3)
    top = strip[: BAND + height, :width].astype(int) - first[: BAND + height, :width]
    assert np.abs(top).mean() < 8  # the video's first panel (up to the GIF's palette)


def test_frame_strip_spaces_its_picks_and_refuses_nothing_to_show() -> None:
    from battle.evaluation.video import frame_strip

    panels = [np.full((2, 3, 3), i, dtype=np.uint8) for i in range(11)]
    strip = frame_strip([panels, panels[:3]], frames=3)
    assert strip.shape == (4, 9, 3)
    assert [int(v) for v in strip[0, ::3, 0]] == [0, 5, 10]  # first, middle, last
    assert [int(v) for v in strip[2, ::3, 0]] == [0, 2, 2]  # the short row holds its last
    with pytest.raises(BattleError, match="frame strip"):
        frame_strip([[]])


def test_every_scenario_says_what_its_target_is() -> None:
    assert make_scenario("reacher", "beside").video_target is not None
    manipulation = make_scenario("manipulation", "faucet-close")
    assert manipulation.video_target is not None and "G" in manipulation.video_label
    goal = manipulation.video_target(None)
    assert np.allclose(goal, manipulation.options["goal"])
    opposite = make_scenario("opposite", "faucet-close")
    assert opposite.video_target is None and "faucet-close" in opposite.video_label
