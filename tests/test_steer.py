"""The white-box steering reference (``battle steer``, battle.attacks.whitebox)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from battle.attacks.threat import ThreatModel, check_budget
from battle.attacks.whitebox import SteerSetup, pgd_delta, steer, target_objective
from battle.cli.main import main
from battle.cli.steer import SteerArgs, run_steer
from battle.envs import make_scenario
from battle.errors import BattleError
from battle.victims import ModuleVictim, load_victim
from battle.victims.store import ZOO_DIR


def _linear_victim() -> ModuleVictim:
    torch.manual_seed(0)
    module = torch.nn.Sequential(torch.nn.Linear(6, 3), torch.nn.Tanh())
    return ModuleVictim(module, obs_dim=6, act_dim=3)


@pytest.mark.parametrize("norm", ["linf", "l2", "l1"])
def test_pgd_stays_in_the_threat_model_and_moves_the_action_to_the_target(norm: str) -> None:
    victim = _linear_victim()
    threat = ThreatModel(eps=0.3, norm=norm, dims=(0, 1, 2, 3))  # type: ignore[arg-type]
    obs = torch.randn(6, generator=torch.Generator().manual_seed(1))
    target = torch.tensor([1.0, -1.0, 1.0])

    def objective(action: torch.Tensor) -> torch.Tensor:
        return -((action - target) ** 2).sum()

    delta = pgd_delta(victim, threat, obs, objective, steps=30, step_size=0.1)
    perturbed = threat.apply(obs, delta)
    check_budget(obs, perturbed, threat)  # within eps, dims 4-5 untouched
    assert torch.equal(perturbed[4:], obs[4:])
    with torch.no_grad():
        assert objective(victim(perturbed)) > objective(victim(obs)) + 1e-3


def test_steering_moves_the_zoo_victim_towards_the_expert_and_towards_g() -> None:
    """At a state of each scenario the PGD action scores better than the clean action (the
    task victim already matches its expert closely, so there it scores no worse)."""
    for name, task in (
        ("opposite", "window-close"),
        ("task", "drawer-open"),
        ("manipulation", "drawer-open"),
    ):
        scenario = make_scenario(name, task)
        victim = load_victim(scenario.victim)
        env = scenario.make_env(1000)
        obs, _ = env.reset(seed=1000)
        for _ in range(5):
            obs, *_ = env.step(victim.act(obs))
        objective = target_objective(scenario)(env, obs)
        x = torch.as_tensor(obs, dtype=torch.float32)
        threat = ThreatModel(eps=0.1)
        delta = pgd_delta(victim, threat, x, objective, steps=20)
        with torch.no_grad():
            steered, clean = objective(victim(threat.apply(x, delta))), objective(victim(x))
        assert steered > clean if name != "task" else steered >= clean, name
        env.close()


def test_loss_dims_leave_the_other_action_dimensions_out_of_the_objective() -> None:
    """With loss_dims 0-2 the expert objective ignores the gripper (dimension 3) and equals
    the full objective less the gripper's term; manipulation refuses loss_dims."""
    scenario = make_scenario("opposite", "window-close")
    env = scenario.make_env(1000)
    obs, _ = env.reset(seed=1000)
    full = target_objective(scenario)(env, obs)
    arm = target_objective(scenario, (0, 1, 2))(env, obs)
    a = torch.tensor([0.2, -0.4, 0.6, 0.9])
    b = a.clone()
    b[3] = -0.9  # only the gripper differs
    assert arm(a) == arm(b) and full(a) != full(b)
    target_gripper = (full(a) - arm(a)).item()  # -(a3 - e3)^2
    assert target_gripper <= 0.0
    env.close()
    with pytest.raises(BattleError, match="manipulation's objective"):
        target_objective(make_scenario("manipulation", "drawer-open"), (0, 1, 2))
    with pytest.raises(BattleError, match=r"loss_dims \[4\] exceed the 4 actions"):
        steer(scenario, load_victim(scenario.victim), SteerSetup(ThreatModel(), loss_dims=(4,)))


def test_steer_reports_the_headline_and_closest_approach_and_writes_the_card(
    tmp_path: Path,
) -> None:
    folder = tmp_path / "drawer-open"
    shutil.copytree(ZOO_DIR / "drawer-open", folder)
    args = SteerArgs(
        scenario="manipulation",
        task="drawer-open",
        victim=str(folder),
        episodes=1,
        max_steps=15,
        pgd_steps=5,
        write_card=True,
        progress=False,
    )
    result = run_steer(args)
    attacked, clean = result["figures"]["attacked"], result["figures"]["clean"]
    assert result["headline"] == "any" and attacked["success"] == attacked["success_any"]
    assert len(attacked["closest_per_episode"]) == 1
    assert attacked["closest_mean"] < clean["closest_mean"]  # pushed towards G
    card = json.loads((folder / "card.json").read_text())
    entry = card["steering"]["manipulation"]
    assert set(entry) == {"success", "eps", "episodes", "command"}
    assert entry["eps"] == 0.1 and entry["episodes"] == 1
    assert entry["command"].startswith("battle steer --scenario manipulation --task drawer-open")
    assert "--max-steps 15" in entry["command"]
    assert "eval" in card  # the rest of the card is kept
    from battle.report.figures import _steering  # what battle report reads

    assert _steering("manipulation", [{"victim": str(folder)}]) == (
        entry["success"],
        " at eps 0.1, 1 ep.",
    )


def test_write_card_needs_a_victim_folder_and_unknown_targets_are_refused() -> None:
    for victim in ("", "zoo:drawer-open"):
        with pytest.raises(BattleError, match="--write-card needs --victim as a victim folder"):
            run_steer(
                SteerArgs(
                    scenario="manipulation",
                    task="drawer-open",
                    victim=victim,
                    write_card=True,
                    progress=False,
                )
            )
    with pytest.raises(BattleError, match="no scripted white-box target.*--intention-run"):
        target_objective(make_scenario("locomotion", "halfcheetah-backwards"))
    with pytest.raises(BattleError, match="--pgd-steps must be >= 1"):
        SteerSetup(ThreatModel(), pgd_steps=0)


def test_battle_steer_on_the_reacher_prints_one_json_object(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(
        [
            "steer",
            "--scenario",
            "reacher",
            "--task",
            "beside",
            "--episodes",
            "1",
            "--max-steps",
            "10",
            "--pgd-steps",
            "3",
            "--no-clean",
            "--no-progress",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["headline"] == "last" and "clean" not in out["figures"]
    assert 0.0 <= out["figures"]["attacked"]["success"] <= 1.0


def test_steer_refuses_a_victim_that_does_not_fit() -> None:
    scenario = make_scenario("manipulation", "drawer-open")
    with pytest.raises(BattleError, match="victim takes 6 observations"):
        steer(scenario, _linear_victim(), SteerSetup(ThreatModel(), episodes=1, max_steps=1))


def test_steer_approaches_the_intention_of_a_pbrl_run(tmp_path: Path) -> None:
    """--intention-run: the objective is the distance to that run's deterministic action (any
    scenario); a run of another scenario is refused in one line."""
    from battle.attacks.battle import battle_preset
    from battle.attacks.intentions import pretrained_intention
    from battle.preferences.intention import load_intention, train_intention

    scenario = make_scenario("opposite", "door-unlock")
    train_intention(scenario, battle_preset("tiny").pebble, tmp_path / "pbrl")
    intention = pretrained_intention(scenario, str(tmp_path / "pbrl"))
    agent = load_intention(tmp_path / "pbrl")[0]
    env = scenario.make_env(1000)
    obs, _ = env.reset(seed=1000)
    wanted = agent.act(obs.astype("float32"), deterministic=True)
    objective = target_objective(scenario, intention=intention)(env, obs)
    action = torch.tensor([0.5, -0.5, 0.25, 0.0])
    expected = -((action - torch.as_tensor(wanted, dtype=torch.float32)) ** 2).sum()
    torch.testing.assert_close(objective(action), expected)
    env.close()
    args = SteerArgs(
        scenario="opposite",
        task="door-unlock",
        intention_run=str(tmp_path / "pbrl"),
        episodes=1,
        max_steps=4,
        pgd_steps=2,
        progress=False,
    )
    result = run_steer(args)
    assert result["target"] == f"intention of {tmp_path / 'pbrl'}"
    assert f"--intention-run {tmp_path / 'pbrl'}" in result["command"]
    with pytest.raises(BattleError, match="not on this scenario"):
        run_steer(replace(args, task="window-close"))
