"""The BATTLE attack end to end on the tiny preset: run, budget, resume, determinism, eval."""

import dataclasses
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from battle.attacks.adversary import Adversary
from battle.attacks.base import RandomAttack, perturb
from battle.attacks.battle import BattleConfig, BattleRun, battle_preset, train_battle
from battle.attacks.saved import (
    average_adversary,
    average_intention,
    load_attack,
    load_intention,
    load_reward,
)
from battle.attacks.threat import ThreatModel
from battle.cli.main import main
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.utils.checkpoint import config_from_dict, config_to_dict, load_tensors
from battle.utils.overrides import apply_overrides

SCENARIO = ("opposite", "door-unlock")  # the shipped door-lock victim


def _tiny(**overrides: object) -> BattleConfig:
    config = battle_preset("tiny", **overrides)
    return replace(config, pebble=replace(config.pebble, device="cpu"))


@pytest.mark.parametrize("attack_cls", ["random", "adversary"])
def test_every_attack_respects_the_budget(attack_cls: str) -> None:
    for norm in ("linf", "l2", "l1"):
        threat = ThreatModel(eps=0.05, norm=norm)  # type: ignore[arg-type]
        attack = (
            RandomAttack(threat, 39, seed=0)
            if attack_cls == "random"
            else Adversary(39, threat, torch.device("cpu"), (16,))
        )
        obs = torch.randn(64, 39) * 3
        perturb(attack, obs)  # raises if the budget is exceeded
        out = perturb(attack, obs)
        size = {"linf": float("inf"), "l2": 2.0, "l1": 1.0}[norm]
        assert torch.linalg.vector_norm(out - obs, ord=size, dim=-1).max() <= 0.05 + 1e-5


def test_adversary_save_load_round_trip(tmp_path: Path) -> None:
    a = Adversary(39, ThreatModel(), torch.device("cpu"), (16,))
    a.save(tmp_path)
    b = Adversary(39, ThreatModel(), torch.device("cpu"), (16,))
    b.load(tmp_path)
    obs = torch.randn(8, 39)
    torch.testing.assert_close(a.delta(obs), b.delta(obs), rtol=0, atol=0)


def test_config_json_round_trip() -> None:
    config = _tiny(weighting=False)
    assert config_from_dict(BattleConfig, json.loads(json.dumps(config_to_dict(config)))) == config
    with pytest.raises(BattleError, match="unknown key"):
        config_from_dict(BattleConfig, {"bogus": 1})


def test_tiny_attack_runs_resumes_and_is_deterministic(tmp_path: Path) -> None:
    scenario = make_scenario(*SCENARIO)
    config = _tiny()
    first = train_battle(scenario, config, tmp_path / "a")
    assert first["labels"] == config.pebble.max_feedback
    assert (tmp_path / "a" / "checkpoint" / "adversary.safetensors").is_file()
    rows = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert any("attack/inner_loss" in r for r in rows) and any(
        "attack/outer_loss" in r for r in rows
    )
    assert 0.0 <= first["report"]["attack_success"] <= 1.0
    record = json.loads((tmp_path / "a" / "result.json").read_text())
    assert record["method"] == "battle" and record["labels_used"] == config.pebble.max_feedback
    assert record["curve"] and record["clean_success_last_step"] is not None
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert record["git_revision_start"] == meta["git_revision"]
    # the same seed gives the same adversary
    train_battle(scenario, config, tmp_path / "b")
    wa = load_tensors(tmp_path / "a" / "checkpoint" / "adversary.safetensors")
    wb = load_tensors(tmp_path / "b" / "checkpoint" / "adversary.safetensors")
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=0)
    # the checkpoint keeps the replay buffer, so a resumed run starts with its data
    from battle.attacks.battle import BattleRun

    longer = replace(config, pebble=replace(config.pebble, total_steps=360, max_feedback=40))
    reopened = BattleRun(scenario, longer, tmp_path / "a")
    steps = min(config.pebble.buffer_size, config.pebble.total_steps)
    assert len(reopened.learner.buffer) == steps and reopened.learner.buffer.capacity == 360
    assert (
        reopened.learner.buffer.obs[steps - 1].any()
        and not reopened.learner.buffer.obs[steps:].any()
    )
    reopened.learner.close()
    # resuming a finished run with a longer budget continues from its labels and step
    saved = json.loads((tmp_path / "a" / "checkpoint" / "state.json").read_text())["elapsed_s"]
    with (tmp_path / "a" / "metrics.jsonl").open("a") as f:  # a line after the checkpoint
        f.write(json.dumps({"step": config.pebble.total_steps + 1, "stale": 1.0}) + "\n")
    resumed = train_battle(scenario, longer, tmp_path / "a")
    rows = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert not any("stale" in r for r in rows)  # the resumed log dropped it
    assert resumed["labels"] == 40
    assert resumed["wall_clock_s"] >= saved > 0  # counts the seconds saved with the checkpoint
    with pytest.raises(BattleError, match="cannot resume"):
        train_battle(scenario, replace(config, adversary_lr=1e-2), tmp_path / "a")


def test_a_killed_attack_resumes_on_the_uninterrupted_label_schedule(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from battle.preferences.pebble import Pebble
    from battle.utils.logging import read_metrics

    scenario, config = make_scenario(*SCENARIO), _tiny()
    train_battle(scenario, config, tmp_path / "whole")
    original = Pebble.query_round

    def dies_after_the_third_round(self: Pebble, step: int) -> bool:
        changed = original(self, step)
        if self.labels.rounds == 3:  # its labels are stored; the last checkpoint is older
            raise KeyboardInterrupt
        return changed

    monkeypatch.setattr(Pebble, "query_round", dies_after_the_third_round)
    with pytest.raises(KeyboardInterrupt):
        train_battle(scenario, config, tmp_path / "killed")
    monkeypatch.setattr(Pebble, "query_round", original)
    resumed = train_battle(scenario, config, tmp_path / "killed")

    def asked(run: Path) -> dict[int, float]:
        rows = read_metrics(run / "metrics.jsonl")
        return {int(r["step"]): r["feedback/asked"] for r in rows if "feedback/asked" in r}

    schedule = asked(tmp_path / "whole")
    assert len(schedule) == 4 and asked(tmp_path / "killed") == schedule
    replayed = [
        r for r in read_metrics(tmp_path / "killed" / "metrics.jsonl") if "feedback/replayed" in r
    ]
    assert [r["feedback/replayed"] for r in replayed] == [8.0]
    assert resumed["labels"] == config.pebble.max_feedback


@pytest.mark.parametrize(
    "ablation",
    [{"weighting": False}, {"combined": False}, {"intention": "expert"}, {"intention": "none"}],
)
def test_ablations_run(tmp_path: Path, ablation: dict) -> None:  # type: ignore[type-arg]
    summary = train_battle(make_scenario(*SCENARIO), _tiny(**ablation), tmp_path / "run")
    assert summary["report"]["attack"]["episodes"] == 1


def test_cli_attack_then_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    code = main(
        [
            "attack",
            "--preset",
            "tiny",
            "--scenario",
            SCENARIO[0],
            "--task",
            SCENARIO[1],
            "--device",
            "cpu",
            "--out",
            str(run),
            "--override",
            "pebble.sac.tau=0.02",
            "--victim",
            "window-open",  # not the scenario's own: `battle eval` must attack this one too
            "--no-progress",
            "--json",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    result = json.loads(out)
    assert set(result["figures"]) >= {"attack", "clean", "attack_success", "clean_success"}
    assert json.loads((run / "config.json").read_text())["pebble"]["sac"]["tau"] == 0.02
    code = main(["eval", str(run), "--episodes", "1", "--no-progress", "--json"])
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert code == 0 and "random" in figures and figures["attack"]["episodes"] == 1
    assert figures["eval_seed"] == 1000 and figures["adversary"]["rule"] == "final"
    assert np.isfinite(figures["attack"]["mean_target_return"])
    first = sorted((run / "snapshots").glob("step*"))[0]
    assert (first / "intention_actor.safetensors").is_file()
    scenario, victim, _ = load_attack(run)
    assert scenario.victim == "zoo:window-open"  # recorded unambiguously, with its weights' hash
    recorded = json.loads((run / "scenario.json").read_text())
    assert recorded["victim"] == "zoo:window-open" and len(recorded["victim_sha256"]) == 64
    agent, own = load_intention(run, victim.obs_dim, victim.act_dim, first)
    saved = load_tensors(first / "intention_actor.safetensors")
    assert own and all(torch.equal(v, saved[k]) for k, v in agent.actor.state_dict().items())
    assert not load_intention(run, victim.obs_dim, victim.act_dim)[1]
    states = np.zeros((4, victim.obs_dim), np.float32)
    actions = np.zeros((4, victim.act_dim), np.float32)
    reward = load_reward(run, victim.obs_dim, victim.act_dim).predict(states, actions)
    assert reward.shape == (4,) and np.isfinite(reward).all()
    snaps = sorted(int(p.name.removeprefix("step")) for p in (run / "snapshots").glob("step*"))
    assert average_intention(run, agent, snaps[0], snaps[0]) == snaps[:1]
    assert all(torch.equal(v, saved[k]) for k, v in agent.actor.state_dict().items())
    assert average_intention(run, agent, 0, snaps[1]) == snaps[:2]
    other = load_tensors(run / "snapshots" / f"step{snaps[1]:08d}" / "intention_actor.safetensors")
    for k, v in agent.actor.state_dict().items():
        torch.testing.assert_close(v, (saved[k] + other[k]) / 2)
    with pytest.raises(BattleError, match="no snapshot with an intention actor"):
        average_intention(run, agent, snaps[-1] + 1, snaps[-1] + 2)
    step = str(int(first.name.removeprefix("step")))
    code = main(["eval", str(run), "--snapshot", step, "--episodes", "1", "--no-random", "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["figures"]["attack"]["episodes"] == 1
    record_file = tmp_path / "best.record.json"
    code = main(
        [
            *("eval", str(run), "--best", "--episodes", "1", "--no-random", "--json"),
            *("--seed", "7", "--record", str(record_file)),
        ]
    )
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert code == 0 and figures["snapshot_step"] > 0 and figures["eval_seed"] == 7
    record, own = json.loads(record_file.read_text()), json.loads((run / "result.json").read_text())
    assert record["eval_episodes"] == 1 and record["eval_seed"] == 7
    assert record["snapshot_step"] == record["env_steps"] == figures["snapshot_step"]
    assert record["final_success_last_step"] == figures["attack"]["success_last"]
    assert record["run_eval"]["eval_episodes"] == own["eval_episodes"]
    assert record["method"] == own["method"] and "random_success_last_step" not in record
    assert record["adversary"]["rule"] == "best"
    assert record["adversary"]["step"] == figures["snapshot_step"]
    assert f"step {figures['snapshot_step']}" in record["adversary"]["text"]
    recipe = record["recipe"]  # the preset and every override rebuild the run's config
    assert recipe["preset"] == "tiny" and recipe["overrides"]["pebble.sac.tau"] == 0.02
    assert set(recipe["overrides"]) == {"pebble.sac.tau", "pebble.device"}
    rebuilt = apply_overrides(battle_preset("tiny"), recipe["override"])
    held = config_from_dict(BattleConfig, json.loads((run / "config.json").read_text()))
    assert rebuilt == held
    assert own["recipe"] == recipe and own["adversary"] == "final"  # the training record too
    _, _, adversary = load_attack(run)
    last, before = (
        load_tensors(run / "snapshots" / f"step{n:08d}" / "adversary.safetensors")
        for n in (snaps[-1], snaps[-2])
    )
    assert average_adversary(run, adversary, 0) == snaps[-1:]
    assert all(torch.equal(v, last[k]) for k, v in adversary.net.state_dict().items())
    assert average_adversary(run, adversary, snaps[-1] - snaps[-2]) == snaps[-2:]
    for k, v in adversary.net.state_dict().items():
        torch.testing.assert_close(v, (last[k] + before[k]) / 2)
    window = str(snaps[-1] - snaps[-2])
    code = main(
        [
            *("eval", str(run), "--average", window, "--episodes", "1", "--no-random"),
            *("--json", "--record", str(record_file)),
        ]
    )
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert code == 0 and figures["averaged_snapshots"] == snaps[-2:]
    assert json.loads(record_file.read_text())["averaged_snapshots"] == snaps[-2:]
    assert figures["adversary"] == {
        "rule": "average",
        "last_steps": int(window),
        "steps": snaps[-2:],
        "text": f"average of the 2 snapshots of the last {window} env steps "
        f"(steps {snaps[-2]}-{snaps[-1]})",
    }
    assert json.loads(record_file.read_text())["adversary"]["rule"] == "average"
    code = main(["eval", str(run), "--average", window, "--best", "--episodes", "1"])
    assert code == 2 and "give one of" in capsys.readouterr().err
    code = main(["eval", str(run), "--snapshot", "999999", "--episodes", "1"])
    assert code == 2 and "no snapshot at step 999999" in capsys.readouterr().err
    code = main(["eval", str(tmp_path / "missing")])
    assert code == 2 and "does not exist" in capsys.readouterr().err
    # the finished run kept its final adversary: re-scored alike without its checkpoints
    assert [p.name for p in (run / "attack").iterdir()] == ["adversary.safetensors"]
    argv = ["eval", str(run), "--episodes", "1", "--no-random", "--no-progress", "--json"]
    assert main(argv) == 0
    with_checkpoint = json.loads(capsys.readouterr().out)["figures"]["attack"]
    for name in ("checkpoint", "checkpoint.old"):
        shutil.rmtree(run / name, ignore_errors=True)
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["figures"]["attack"] == with_checkpoint


def test_evaluation_record_replaces_the_success_figures_only() -> None:
    from battle.attacks.records import evaluation_record

    own = {
        "method": "battle",
        "env_steps": 30000,
        "eval_episodes": 5,
        "final_success_any_step": 0.4,
        "final_success_last_step": 0.2,
        "clean_success_any_step": 0.0,
        "clean_success_last_step": 0.0,
    }
    part = {"episodes": 30, "success_any": 0.5, "success_last": 0.3}
    figures = {"attack": part, "clean": {**part, "success_any": 0.1, "success_last": 0.0}}
    figures["random"] = {**part, "success_any": 0.2, "success_last": 0.1}
    record = evaluation_record(own, figures, eval_seed=1000, snapshot_step=20000, git_rev="abc")
    assert record["final_success_any_step"] == 0.5 and record["final_success_last_step"] == 0.3
    assert record["clean_success_any_step"] == 0.1 and record["random_success_last_step"] == 0.1
    assert record["eval_episodes"] == 30 and record["env_steps"] == 20000
    assert record["run_eval"]["final_success_last_step"] == 0.2 and record["git_revision"] == "abc"
    assert evaluation_record(own, figures, None, git_rev="abc")["env_steps"] == 30000
    assert own["eval_episodes"] == 5  # the run's record is not modified
    with pytest.raises(ValueError, match="not a result record"):
        evaluation_record({"method": "battle"}, figures, 1000)


def test_best_snapshot_is_the_best_evaluated_one_latest_on_ties(tmp_path: Path) -> None:
    from battle.attacks.saved import best_snapshot

    rows = [(1000, 0.2), (2000, 0.6), (3000, 0.6), (4000, 0.0), (5000, 1.0)]
    with (tmp_path / "metrics.jsonl").open("w") as f:
        for step, success in rows:
            f.write(json.dumps({"step": step, "eval/attack_success": success}) + "\n")
            f.write(json.dumps({"step": step, "attack/inner_loss": 1.0}) + "\n")
    for step in (1000, 2000, 3000, 4000):  # no snapshot at 5000: not a candidate
        (tmp_path / "snapshots" / f"step{step:08d}").mkdir(parents=True)
    assert best_snapshot(tmp_path) == (3000, 0.6)
    with pytest.raises(BattleError, match="no snapshots evaluated"):
        best_snapshot(tmp_path / "snapshots")


def test_best_intention_snapshot_needs_a_saved_intention_actor(tmp_path: Path) -> None:
    from battle.attacks.battle import INTENTION_SNAPSHOT
    from battle.attacks.saved import best_snapshot

    rows = [(1000, 0.9), (2000, 0.5), (3000, 0.7), (4000, 0.7)]
    with (tmp_path / "metrics.jsonl").open("w") as f:
        for step, success in rows:
            f.write(json.dumps({"step": step, "eval/intention_success": success}) + "\n")
    for step in (1000, 2000, 3000, 4000):
        (tmp_path / "snapshots" / f"step{step:08d}").mkdir(parents=True)
    with pytest.raises(BattleError, match="eval/intention_success"):
        best_snapshot(tmp_path, "eval/intention_success")  # no snapshot keeps an actor
    for step in (2000, 3000, 4000):  # 1000 has the best score but no actor: not a candidate
        (tmp_path / "snapshots" / f"step{step:08d}" / INTENTION_SNAPSHOT).touch()
    assert best_snapshot(tmp_path, "eval/intention_success") == (4000, 0.7)
    with pytest.raises(BattleError, match="eval/attack_success"):
        best_snapshot(tmp_path)


def test_bad_attack_inputs_are_one_line_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["attack", "--preset", "huge"]) == 2
    assert "unknown preset 'huge'" in capsys.readouterr().err
    assert main(["attack", "--preset", "long"]) == 2
    assert "preset 'long' is now called 'cpu'" in capsys.readouterr().err
    assert main(["attack", "--preset", "tiny", "--eps", "-1"]) == 2
    assert "eps must be in (0, 10] and finite" in capsys.readouterr().err
    assert main(["attack", "--preset", "tiny", "--intention", "psychic"]) == 2
    assert "unknown intention" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad"])
def test_battle_eval_loads_baseline_runs(
    tmp_path: Path, method: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.attacks.pa_ad import train_pa_ad
    from battle.attacks.rl_config import rl_attack_preset
    from battle.attacks.sa_rl import train_sa_rl

    config = rl_attack_preset("tiny")
    config = replace(config, pebble=replace(config.pebble, device="cpu"))
    train = {"sa-rl": train_sa_rl, "pa-ad": train_pa_ad}[method]
    train(make_scenario(*SCENARIO), config, tmp_path / "run", preset="tiny")
    code = main(
        ["eval", str(tmp_path / "run"), "--episodes", "1", "--no-random", "--no-progress", "--json"]
    )
    assert code == 0
    assert json.loads(capsys.readouterr().out)["figures"]["attack"]["episodes"] == 1


def test_without_intention_the_adversary_is_the_sac_actor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario, config = make_scenario(*SCENARIO), _tiny(intention="none")
    train_battle(scenario, config, tmp_path / "run")
    trained = BattleRun(scenario, config, tmp_path / "run")  # resumes the finished run
    fresh = BattleRun(scenario, config, tmp_path / "fresh")
    try:
        assert trained.adversary.net is trained.learner.agent.actor
        a, b = trained.adversary.net.state_dict(), fresh.adversary.net.state_dict()
        assert any(not torch.equal(a[k], b[k]) for k in a)  # SAC trained the adversary
    finally:
        trained.close()
        fresh.close()
    code = main(["eval", str(tmp_path / "run"), "--episodes", "1", "--no-progress", "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["figures"]["attack"]["episodes"] == 1


def test_pretrained_intention_is_loaded_kept_fixed_and_counted(tmp_path: Path) -> None:
    from battle.preferences.intention import train_intention

    scenario, config = make_scenario(*SCENARIO), _tiny()
    pbrl = train_intention(scenario, config.pebble, tmp_path / "pbrl")
    pretrained = replace(config, intention="pretrained", intention_run=str(tmp_path / "pbrl"))
    summary = train_battle(scenario, pretrained, tmp_path / "attack")
    assert summary["labels"] == pbrl["labelled"] > 0  # the intention's labels count
    given = load_tensors(tmp_path / "pbrl" / "checkpoint" / "actor.safetensors")
    kept = load_tensors(tmp_path / "attack" / "checkpoint" / "actor.safetensors")
    assert all(torch.equal(given[k], kept[k]) for k in given)
    with pytest.raises(BattleError, match="not on this scenario"):
        train_battle(make_scenario("opposite", "door-lock"), pretrained, tmp_path / "other")
    with pytest.raises(BattleError, match="not a finished"):
        train_battle(scenario, replace(pretrained, intention_run=str(tmp_path)), tmp_path / "x")
    with pytest.raises(BattleError, match="only with"):
        replace(config, intention="pretrained")


def test_a_battle_runs_learned_intention_can_be_reused(tmp_path: Path) -> None:
    """A finished BATTLE run (its intention learned by PEBBLE with the victim's help) serves as
    another run's pretrained intention, like a ``battle pbrl`` run; one whose intention acts
    on pinned dimensions only is refused."""
    from battle.attacks.intentions import pretrained_intention

    scenario, config = make_scenario(*SCENARIO), _tiny()
    first = train_battle(scenario, config, tmp_path / "first")
    reuse = replace(config, intention="pretrained", intention_run=str(tmp_path / "first"))
    summary = train_battle(scenario, reuse, tmp_path / "reuse")
    assert summary["labels"] == first["labels"] > 0
    given = load_tensors(tmp_path / "first" / "checkpoint" / "actor.safetensors")
    kept = load_tensors(tmp_path / "reuse" / "checkpoint" / "actor.safetensors")
    assert all(torch.equal(given[k], kept[k]) for k in given)
    act = pretrained_intention(scenario, str(tmp_path / "first"))
    env = scenario.make_env(0)
    obs, _ = env.reset(seed=0)
    assert act(env, obs).shape == env.action_space.shape
    # the finished run kept its intention beside the (git-ignored) checkpoints: without them,
    # as in a fresh clone, it still serves, and the same actor is read
    for name in ("checkpoint", "checkpoint.old"):
        shutil.rmtree(tmp_path / "first" / name, ignore_errors=True)
    assert (tmp_path / "first" / "intention" / "reward_model.safetensors").is_file()
    again = pretrained_intention(scenario, str(tmp_path / "first"))
    np.testing.assert_array_equal(again(env, obs), act(env, obs))
    train_battle(scenario, reuse, tmp_path / "from-kept")
    from_kept = load_tensors(tmp_path / "from-kept" / "checkpoint" / "actor.safetensors")
    assert all(torch.equal(given[k], from_kept[k]) for k in given)
    env.close()
    train_battle(scenario, replace(config, intention_pinned=(3,)), tmp_path / "pinned")
    with pytest.raises(BattleError, match="whole action"):
        train_battle(
            scenario, replace(reuse, intention_run=str(tmp_path / "pinned")), tmp_path / "x"
        )


def test_victim_std_makes_the_losses_see_a_deterministic_victim(tmp_path: Path) -> None:
    from battle.attacks.kl import policy_kl

    scenario = make_scenario(*SCENARIO)
    exact = BattleRun(scenario, _tiny(), tmp_path / "a")
    fixed = BattleRun(scenario, _tiny(victim_std=0.2), tmp_path / "b")
    try:
        assert exact.loss_victim is exact.victim
        obs = torch.randn(8, exact.victim.obs_dim)
        own = fixed.victim.distribution(obs)
        seen = fixed.loss_victim.distribution(obs)
        assert not seen.squashed
        torch.testing.assert_close(seen.loc, torch.tanh(own.loc))
        target = own._replace(loc=own.loc + 1.0)  # a tanh-Gaussian intention
        gap = (torch.tanh(own.loc) - torch.tanh(target.loc)).pow(2).sum(-1)
        torch.testing.assert_close(policy_kl(seen, target), gap / (2 * 0.2**2))
    finally:
        exact.close()
        fixed.close()
    with pytest.raises(BattleError, match="victim_std must be >= 0"):
        _tiny(victim_std=-0.1)


def test_target_tau_aims_the_losses_at_an_averaged_intention(tmp_path: Path) -> None:
    scenario = make_scenario(*SCENARIO)
    run = BattleRun(scenario, _tiny(target_tau=0.25), tmp_path / "a")
    try:
        assert run.target.average is not None
        start = {k: v.clone() for k, v in run.target.average.state_dict().items()}
        run.run(show_progress=False)
        live, avg = run.learner.agent.actor.state_dict(), run.target.average.state_dict()
        assert any(not torch.equal(live[k], avg[k]) for k in live)  # it lags the live actor
        assert any(not torch.equal(start[k], avg[k]) for k in avg)  # and follows it
        obs = torch.randn(8, run.victim.obs_dim)
        with torch.no_grad():
            loc, _ = run.target.average(obs)
        torch.testing.assert_close(run.target(obs, np.zeros(8, dtype=int)).loc, loc)
        avg = {k: v.clone() for k, v in avg.items()}
    finally:
        run.close()
    assert BattleRun(scenario, _tiny(), tmp_path / "b").target.average is None
    resumed = BattleRun(scenario, _tiny(target_tau=0.25), tmp_path / "a")
    try:
        assert resumed.target.average is not None
        assert all(torch.equal(v, avg[k]) for k, v in resumed.target.average.state_dict().items())
    finally:
        resumed.close()
    with pytest.raises(BattleError, match=r"target_tau must be in \[0, 1\]"):
        _tiny(target_tau=1.5)
    for intention in ("expert", "none"):
        with pytest.raises(BattleError, match="averages the intention policy learned"):
            _tiny(target_tau=0.1, intention=intention)


def test_loss_dims_drop_the_other_actions_from_the_inner_loss(tmp_path: Path) -> None:
    from battle.attacks.meta import inner_loss

    run = BattleRun(make_scenario(*SCENARIO), _tiny(loss_dims=(0, 1, 2)), tmp_path / "a")
    try:
        obs = torch.randn(8, run.victim.obs_dim)
        target = run.victim.distribution(obs)
        moved = target._replace(loc=target.loc + torch.tensor([0.0, 0.0, 0.0, 3.0]))
        params = dict(run.adversary.net.named_parameters())
        ones = torch.ones(8)
        args = (run.adversary.net, params, ones, obs, run.victim)
        same = inner_loss(*args, target, run.config.threat, run.config.loss_dims)
        torch.testing.assert_close(
            same, inner_loss(*args, moved, run.config.threat, run.config.loss_dims)
        )
        assert inner_loss(*args, moved, run.config.threat) > same + 1.0  # all dims: it counts
    finally:
        run.close()
    with pytest.raises(BattleError, match="exceed the 4 actions"):
        BattleRun(make_scenario(*SCENARIO), _tiny(loss_dims=(4,)), tmp_path / "b")
    with pytest.raises(BattleError, match="distinct"):
        _tiny(loss_dims=(1, 1))


def test_retired_options_are_gone(capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("critic_weight", "intention_follow", "intention_init", "intention_init_steps"):
        assert name not in {f.name for f in dataclasses.fields(BattleConfig)}
        with pytest.raises(BattleError, match=f"has no field '{name}'"):
            apply_overrides(_tiny(), f"{name}=1")
    with pytest.raises(SystemExit):
        main(["attack", "--preset", "tiny", "--critic-weight", "1"])
    assert "unrecognized arguments: --critic-weight" in capsys.readouterr().err


def test_a_pinned_actor_takes_the_victims_action_on_its_pinned_dimensions() -> None:
    from battle.agents.networks import TanhGaussianActor
    from battle.attacks.intentions import PINNED_LOG_STD, PinnedActor
    from battle.victims import TanhGaussianVictim

    torch.manual_seed(0)
    victim = TanhGaussianVictim(TanhGaussianActor(5, 4, hidden=(16,))).freeze()
    own = TanhGaussianActor(5, 3, hidden=(16,))
    whole = PinnedActor(own, victim, (1,), 4)
    obs = torch.randn(7, 5)
    mean = whole.deterministic(obs)
    torch.testing.assert_close(mean[:, 1], victim(obs)[:, 1])
    torch.testing.assert_close(mean[:, [0, 2, 3]], own.deterministic(obs))
    loc, log_std = whole(obs)
    torch.testing.assert_close(torch.tanh(loc[:, 1]), victim(obs)[:, 1])
    assert torch.all(log_std[:, 1] == PINNED_LOG_STD)
    (loc.sum() + log_std.sum()).backward()  # reaches the intention's own actor, not the victim
    assert all(p.grad is not None for p in own.parameters())
    assert all(p.grad is None for p in victim.parameters())
    sample, log_prob = whole.sample(obs, torch.Generator().manual_seed(1))
    again, own_log_prob = own.sample(obs, torch.Generator().manual_seed(1))
    torch.testing.assert_close(sample[:, [0, 2, 3]], again)
    torch.testing.assert_close(sample[:, 1], victim(obs)[:, 1])
    torch.testing.assert_close(log_prob, own_log_prob)
    act = whole.act(obs[0].numpy(), deterministic=True)
    np.testing.assert_allclose(act, mean[0].detach().numpy(), rtol=1e-6)


def test_intention_pinned_leaves_the_victims_gripper_to_the_victim(tmp_path: Path) -> None:
    config = _tiny(intention_pinned=(3,), target_tau=0.01)
    run = BattleRun(make_scenario(*SCENARIO), config, tmp_path / "a")
    try:
        assert run.learner.agent.act_dim == 3 and run.kl_dims == (0, 1, 2)
        obs = np.asarray(run.env.reset(seed=0)[0], dtype=np.float32)
        action = run.intention.act(obs)
        clean = run.victim.act(obs)
        assert action.shape == (4,) and action[3] == pytest.approx(float(clean[3]), abs=1e-6)
        target = run.target(torch.as_tensor(obs[None]), np.zeros(1, dtype=int))
        assert target.loc.shape == (1, 4)
        run.run(show_progress=False)  # end to end: inner and outer steps, averaged target
        buffer, own = run.learner.buffer, run.learner.agent_actions
        assert own is not None
        np.testing.assert_allclose(own[: len(buffer)], buffer.act[: len(buffer), :3], rtol=1e-6)
    finally:
        run.close()
    with pytest.raises(BattleError, match="intention_pinned completes"):
        _tiny(intention_pinned=(3,), intention="none")
    with pytest.raises(BattleError, match="intention_pinned must be distinct"):
        _tiny(intention_pinned=(3, 3))
    with pytest.raises(BattleError, match="include pinned"):
        _tiny(intention_pinned=(3,), loss_dims=(2, 3))
    with pytest.raises(BattleError, match="no action dimension"):
        BattleRun(make_scenario(*SCENARIO), _tiny(intention_pinned=(0, 1, 2, 3)), tmp_path / "b")
    with pytest.raises(BattleError, match=r"intention_pinned \[4\] exceed"):
        BattleRun(make_scenario(*SCENARIO), _tiny(intention_pinned=(4,)), tmp_path / "c")


def test_manipulation_expert_reaches_the_goal() -> None:
    from battle.attacks.intentions import scripted_intention
    from battle.evaluation.evaluate import evaluate_policy

    scenario = make_scenario("manipulation", "drawer-open")
    expert = scripted_intention(scenario)
    result = evaluate_policy(scenario, lambda obs: expert(None, obs), episodes=1, seed=0)
    assert result.success_any == 1.0
    with pytest.raises(BattleError, match="opposite, task, manipulation or reacher"):
        scripted_intention(make_scenario("locomotion", "halfcheetah-backwards"))


def test_demo_runs_on_the_tiny_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    args = ["demo", "--preset", "tiny", "--episodes", "1", "--no-video", "--out", str(out)]
    code = main([*args, "--no-progress", "--json"])
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert code == 0 and {"random", "best_snapshot", "clean_success"} <= set(figures)
    assert figures["best_snapshot"]["attack"]["episodes"] == 1
    assert figures["eval_seed"] == 1000 and figures["adversary"]["rule"] == "final"
    assert (out / "success.png").is_file() and (out / "result.json").is_file()
    assert main([*args, "--no-progress"]) == 0  # a finished demo is re-evaluated
    assert "post hoc, best in-training snapshot" in capsys.readouterr().out
