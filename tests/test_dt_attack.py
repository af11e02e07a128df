"""Attacks against a victim with memory: a tiny Decision Transformer on HalfCheetah.

The DT is trained here on a tiny dataset (seconds, learns nothing); what is tested is the
wiring: ``load_victim`` resolves the DT folder, evaluation feeds the DT its perturbed
context, BATTLE stores each replay state's context and the losses read it back.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("transformers")

from battle.attacks.base import RandomAttack, evaluate_attack
from battle.attacks.battle import BattleRun, battle_preset, train_battle
from battle.attacks.threat import ThreatModel
from battle.cli.main import main
from battle.envs import make_scenario
from battle.envs.locomotion import make_locomotion_env
from battle.errors import BattleError
from battle.victims import ModuleVictim, load_victim, victim_record
from battle.victims.datasets import collect_dataset, load_trajectories
from battle.victims.dt import DTVictim
from battle.victims.dt_train import TINY, train_dt
from battle.victims.memory import ContextBound, kept_live

OBS, ACT = 17, 6
TASK = ("locomotion", "halfcheetah-backwards")


@pytest.fixture(scope="module")
def dt_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = make_locomotion_env("halfcheetah-backwards", 0)
    root = tmp_path_factory.mktemp("dt-attack")
    data = root / "data"
    collect_dataset(env, lambda obs: np.tanh(obs[:ACT]), data, episodes=3, seed=5, max_steps=12)
    env.close()
    train_dt(load_trajectories(data), TINY, root / "victim")
    return root / "victim"


def test_load_victim_resolves_a_dt_folder(dt_folder: Path) -> None:
    victim = load_victim(str(dt_folder))
    assert isinstance(victim, DTVictim) and victim.context_length == TINY.context
    record = victim_record(str(dt_folder))
    assert record["victim"] == str(dt_folder.resolve()) and len(record["victim_sha256"]) == 64


def _spy(dt: DTVictim, seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]) -> None:
    """Record each acting query's (state, context states, context time steps)."""
    predict = dt.predict

    def spy(obs: torch.Tensor, context):  # type: ignore[no-untyped-def]
        seen.append((obs[0].clone(), context.states[0].clone(), context.timesteps[0].clone()))
        return predict(obs, context)

    dt.predict = spy  # type: ignore[method-assign]


def test_evaluation_feeds_the_dt_its_perturbed_context(dt_folder: Path) -> None:
    dt = load_victim(str(dt_folder))
    assert isinstance(dt, DTVictim)
    scenario = make_scenario(*TASK, victim=dt, min_steps=5)
    dt.reset()
    dt(torch.zeros(OBS))
    dt.record(np.zeros(ACT), 1.0)  # a live episode elsewhere (a training run's) ...
    before = dt.snapshot()
    seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    _spy(dt, seen)
    attack = RandomAttack(ThreatModel(eps=0.5), OBS, seed=0)
    report = evaluate_attack(scenario, dt, attack, episodes=2, seed=3, with_clean=True, max_steps=6)
    assert report.attack.env_steps == report.clean.env_steps == 12
    attacked = seen[:12]
    for t, (_, past, steps) in enumerate(attacked):
        assert int(steps[-1]) == t % 6  # reset at each episode start, one step per env step
        if t % 6:  # the last past state is the perturbed one the DT was asked about
            torch.testing.assert_close(past[-1], attacked[t - 1][0])
    # ... is kept as it was; the clean run differs from the attacked one
    after = dt.snapshot()
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert not torch.allclose(seen[1][1][-1], seen[13][1][-1])  # perturbed vs clean first state
    with kept_live(dt):
        dt.reset()
    assert int(dt.snapshot().timesteps[0, -1]) == 1


def test_battle_stores_contexts_and_the_losses_read_them(dt_folder: Path, tmp_path: Path) -> None:
    scenario = make_scenario(*TASK, victim=str(dt_folder), min_steps=5)
    config = battle_preset("tiny")
    run = BattleRun(scenario, config, tmp_path / "run")
    try:
        run.run(show_progress=False)
        buffer, contexts = run.learner.buffer, run.contexts
        assert contexts is not None
        steps = contexts.data["context_timesteps"][:, -1]
        random = config.pebble.random_steps
        # during the random steps nobody asked the DT: it remembered the env's own states
        for i in range(1, random):
            if steps[i] > 0:
                np.testing.assert_allclose(
                    contexts.data["context_states"][i, -1], buffer.obs[i - 1]
                )
                np.testing.assert_allclose(
                    contexts.data["context_actions"][i, -1], buffer.act[i - 1]
                )
                assert steps[i] == steps[i - 1] + 1
        assert (steps[: len(buffer)] < config.pebble.max_episode_steps).all() and steps.max() > 0
        # the losses see each replay state in its own stored context
        idx = np.arange(8)
        bound = run.batch_victim(idx)
        assert isinstance(bound, ContextBound)
        obs = torch.as_tensor(buffer.obs[idx])
        for row in (0, 5):
            single = run.batch_victim(idx[row : row + 1])
            torch.testing.assert_close(bound(obs)[row], single(obs[row : row + 1])[0])
        assert isinstance(run.victim, DTVictim)  # not what the live context would give
        assert not torch.allclose(bound(obs), run.victim(obs, run.victim.snapshot(len(idx))))
        metrics = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
        inner = [m["attack/inner_loss"] for m in metrics if "attack/inner_loss" in m]
        outer = [m["attack/outer_loss"] for m in metrics if "attack/outer_loss" in m]
        assert inner and outer and np.isfinite(inner + outer).all()
    finally:
        run.close()
    resumed = BattleRun(
        scenario, config, tmp_path / "run"
    )  # contexts come back from the checkpoint
    try:
        assert resumed.contexts is not None
        for name, array in contexts.data.items():
            np.testing.assert_array_equal(
                resumed.contexts.data[name][: len(buffer)], array[: len(buffer)]
            )
    finally:
        resumed.close()
    fixed = BattleRun(scenario, battle_preset("tiny", victim_std=0.2), tmp_path / "std")
    try:
        wrapped = fixed.batch_victim(np.arange(4))
        assert isinstance(wrapped, ModuleVictim) and wrapped.fixed_std == 0.2
        pinned = battle_preset("tiny", intention_pinned=(0,))
        with pytest.raises(BattleError, match="memory"):
            BattleRun(scenario, pinned, tmp_path / "pin")
        with pytest.raises(BattleError, match="memory"):  # refused before anything is written
            train_battle(scenario, pinned, tmp_path / "pin2")
        assert not (tmp_path / "pin2").exists()
    finally:
        fixed.close()


def test_cli_attack_and_eval_a_dt(dt_folder: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    args = ["attack", "--preset", "tiny", "--scenario", TASK[0], "--task", TASK[1]]
    args += ["--victim", str(dt_folder), "--out", str(run), "--no-progress", "--json"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1", "--no-progress", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert {"attack", "clean", "random"} <= set(figures)
    assert figures["attack"]["episodes"] == figures["random"]["episodes"] == 1
    for name in ("attack", "clean", "random"):  # whole 1000-step episodes
        assert figures[name]["env_steps"] == 1000 and np.isfinite(figures[name]["mean_env_return"])


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad"])
def test_baselines_attack_a_dt(dt_folder: Path, tmp_path: Path, method: str) -> None:
    from dataclasses import replace

    from battle.attacks.pa_ad import train_pa_ad
    from battle.attacks.rl_config import rl_attack_preset
    from battle.attacks.sa_rl import train_sa_rl

    config = rl_attack_preset("tiny")
    config = replace(config, pebble=replace(config.pebble, device="cpu"))
    dt = load_victim(str(dt_folder))
    assert isinstance(dt, DTVictim)
    seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    _spy(dt, seen)
    scenario = make_scenario(*TASK, victim=str(dt_folder), min_steps=5)
    train = {"sa-rl": train_sa_rl, "pa-ad": train_pa_ad}[method]
    train(scenario, config, tmp_path / "run", preset="tiny", victim=dt)
    # the DT's context grew along each training episode (the env told it every step)
    horizon = config.pebble.max_episode_steps
    assert horizon is not None
    steps = [int(s[-1]) for _, _, s in seen]
    assert set(steps) == set(range(horizon))
    # (a DT told nothing in training would see nearly every training step as a first step)
    assert len(seen) > config.pebble.total_steps and steps.count(0) < len(seen) / 10
    assert (tmp_path / "run" / "result.json").is_file()


def test_video_feeds_the_dt_its_context(dt_folder: Path, tmp_path: Path) -> None:
    pytest.importorskip("imageio")
    from battle.evaluation.video import record_episodes

    dt = load_victim(str(dt_folder))
    assert isinstance(dt, DTVictim)
    seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    _spy(dt, seen)
    scenario = make_scenario(*TASK, victim=dt, min_steps=5)
    out = record_episodes(scenario, {"clean": dt.act}, tmp_path / "v.gif", 1, 0, 4, victim=dt)
    assert (tmp_path / "v.gif").is_file() and out["frames"] > 0
    assert [int(s[-1]) for _, _, s in seen] == [0, 1, 2, 3]


@pytest.mark.parametrize("robot", ["halfcheetah", "walker2d"])
def test_locomotion_videos_follow_the_robot(robot: str) -> None:
    """The render env films from the model's tracking camera: a robot moved 20 m along x is
    still in the frame (the default free camera would lose it), and a video spans
    ``video_steps`` steps."""
    from battle.evaluation.video import camera_of, project

    env = make_locomotion_env(robot, 0, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        u = env.unwrapped
        pixels = []
        for shift in (0.0, 20.0):
            qpos = u.data.qpos.copy()
            qpos[0] += shift
            u.set_state(qpos, u.data.qvel.copy())
            frame = env.render()
            torso = u.data.body("torso").xpos.copy()
            pixel = project(camera_of(env), torso)
            assert pixel is not None
            pixels.append(pixel)
            assert 0 <= pixel[0] < frame.shape[1] and 0 <= pixel[1] < frame.shape[0]
        assert abs(pixels[0][0] - pixels[1][0]) < frame.shape[1] / 4
    finally:
        env.close()
    task = "halfcheetah-backwards" if robot == "halfcheetah" else "walker2d-one-foot"
    scenario = make_scenario("locomotion", task)
    frames = scenario.video_steps // scenario.video_stride
    assert scenario.video_steps >= 300 and 100 <= frames <= 250


def test_steer_resets_the_dt_each_episode_and_feeds_it_the_steered_states(dt_folder: Path) -> None:
    """battle steer's episodes run the DT like evaluation does: reset at each start, one
    context step per env step, the committed state the steered one (not a PGD probe)."""
    from battle.attacks.whitebox import SteerSetup, steer

    dt = load_victim(str(dt_folder))
    assert isinstance(dt, DTVictim)
    scenario = make_scenario(*TASK, victim=dt, min_steps=5)
    seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    _spy(dt, seen)
    setup = SteerSetup(ThreatModel(eps=0.3), episodes=2, seed=3, pgd_steps=2, max_steps=6)
    figures = steer(scenario, dt, setup, intention=lambda env, obs: np.ones(ACT))
    assert figures["attacked"]["success"] == 0.0  # six steps cannot run backwards
    per_step = setup.pgd_steps + 2  # the probes of PGD, then the chosen state
    attacked, clean = seen[: 12 * per_step], seen[12 * per_step :]
    assert [int(q[2][-1]) for q in attacked] == [t % 6 for t in range(12) for _ in range(per_step)]
    assert [int(q[2][-1]) for q in clean] == [t % 6 for t in range(12)]
    chosen = attacked[per_step - 1 :: per_step]
    for t in range(1, 6):  # the past the DT sees is the steered state it acted on
        torch.testing.assert_close(chosen[t][1][-1], chosen[t - 1][0])


def test_compare_runs_every_method_against_the_given_victim(
    dt_folder: Path, tmp_path: Path
) -> None:
    """battle compare --victim --eps: the baselines attack a DT within that budget (locomotion
    has no zoo victim, so without --victim it is refused before any run; a victim of other
    sizes too)."""
    out = tmp_path / "compare"
    argv = ["compare", "--scenario", "locomotion", "--task", "halfcheetah-backwards"]
    tail = ["--seeds", "0", "--preset", "tiny", "--episodes", "1", "--out", str(out)]
    methods = ["--methods", "random,sa-rl:oracle", "--eps", "0.5", "--test-episodes", "1"]
    code = main([*argv, "--victim", str(dt_folder), *methods, *tail])
    assert code == 0
    for run in ("random-seed0", "sa-rl-oracle-seed0"):
        scenario = json.loads((out / run / "scenario.json").read_text())
        assert scenario["victim"] == str(dt_folder.resolve())
        assert json.loads((out / run / "result.json").read_text())["eps"] == 0.5
    assert f"eps 0.5, victim {dt_folder}" in (out / "comparison.md").read_text()
    assert json.loads((out / "random-seed0" / "test.json").read_text())["figures"]["eval_seed"]
    with pytest.raises(BattleError, match="no zoo victim: give --victim"):
        from battle.cli.compare import CompareArgs, compare

        compare(CompareArgs(scenario="locomotion", task="halfcheetah-backwards", out=str(out)))
    with pytest.raises(BattleError, match="victim takes 39 observations"):
        compare(
            CompareArgs(
                scenario="locomotion",
                task="halfcheetah-backwards",
                victim="door-lock",
                out=str(tmp_path / "other"),
            )
        )
