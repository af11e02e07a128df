"""SA-RL, PA-AD and Random baselines: budget, save/load, determinism, tiny runs, compare."""

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch import nn

from battle.attacks.base import RandomAttack, perturb
from battle.attacks.battle import battle_preset
from battle.attacks.pa_ad import PAADAttack, actor_delta, load_pa_ad, train_pa_ad
from battle.attacks.ppo_attack import PPOAttack
from battle.attacks.rl_config import PAADActorConfig, RLAttackConfig, rl_attack_preset
from battle.attacks.sa_rl import SARLAttack, load_sa_rl, train_sa_rl
from battle.attacks.saved import load_attack
from battle.attacks.threat import ThreatModel, check_budget
from battle.cli.compare import CompareArgs, compare
from battle.cli.evaluate import EvalRunArgs, eval_run
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.experiments.methods import format_comparison, summarise
from battle.utils.logging import read_metrics
from battle.victims.base import ModuleVictim

SCENARIO = ("opposite", "door-unlock")  # the shipped door-lock victim
OBS, ACT = 39, 4
TRAIN = {"sa-rl": train_sa_rl, "pa-ad": train_pa_ad}


def _linear_victim(seed: int = 0) -> ModuleVictim:
    torch.manual_seed(seed)
    lin = nn.Linear(OBS, ACT)
    with torch.no_grad():
        lin.weight.normal_(0.0, 0.3)
        lin.bias.zero_()
    return ModuleVictim(lin, OBS, ACT)


def _attack(method: str, threat: ThreatModel, seed: int = 0) -> Any:
    ppo = rl_attack_preset("tiny").ppo
    if method == "sa-rl":
        return SARLAttack(OBS, ACT, threat, ppo, seed=seed)
    if method == "pa-ad":
        return PAADAttack(OBS, ACT, threat, ppo, _linear_victim(), seed=seed)
    if method == "random-net":
        from battle.attacks.adversary import untrained_adversary

        return untrained_adversary(OBS, threat, seed, hidden=(32, 32))
    return RandomAttack(threat, OBS, seed)


def _tiny(**pebble: Any) -> RLAttackConfig:
    config = rl_attack_preset("tiny")
    return replace(config, pebble=replace(config.pebble, **pebble))


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad", "random", "random-net"])
@pytest.mark.parametrize(
    "threat",
    [
        ThreatModel(0.1),
        ThreatModel(0.3, "l2"),
        ThreatModel(0.2, "l1"),
        ThreatModel(0.1, dims=(0, 3)),
    ],
)
def test_every_baseline_respects_the_budget(method: str, threat: ThreatModel) -> None:
    attack = _attack(method, threat)
    obs = torch.randn(16, OBS)
    for deterministic in (True, False):
        seen = perturb(attack, obs, deterministic)
        check_budget(obs, seen, threat)
        if threat.norm == "linf" and not threat.dims and method == "pa-ad":
            # FGSM spends the whole L-inf budget on every dimension, as in the authors' code
            assert torch.allclose((seen - obs).abs(), torch.full_like(obs, threat.eps), atol=1e-6)


def test_over_budget_is_caught() -> None:
    obs = torch.zeros(2, OBS)
    with pytest.raises(BattleError):
        check_budget(obs, obs + 0.2, ThreatModel(0.1))


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad"])
def test_save_load_round_trip_gives_identical_deltas(method: str, tmp_path: Path) -> None:
    threat = ThreatModel(0.1)
    attack: PPOAttack = _attack(method, threat, seed=3)
    with torch.no_grad():
        for p in attack.ppo.policy.parameters():
            p.add_(0.1 * torch.randn_like(p))
    attack.save(tmp_path)
    loaded = load_sa_rl(tmp_path) if method == "sa-rl" else load_pa_ad(tmp_path, _linear_victim())
    assert loaded.threat == threat and loaded.ppo_config == attack.ppo_config
    obs = torch.randn(8, OBS)
    for deterministic in (True, False):
        attack.reseed(7)
        loaded.reseed(7)
        assert torch.equal(attack.delta(obs, deterministic), loaded.delta(obs, deterministic))
    other = load_pa_ad if method == "sa-rl" else load_sa_rl
    with pytest.raises(BattleError):
        other(tmp_path, _linear_victim())  # type: ignore[operator]


def test_sa_rl_delta_is_the_clipped_policy_mean() -> None:
    attack = SARLAttack(OBS, ACT, ThreatModel(0.1), rl_attack_preset("tiny").ppo)
    obs = torch.randn(4, OBS)
    with torch.no_grad():
        loc, _ = attack.ppo.policy.dist_params(obs)
    assert torch.equal(attack.delta(obs), loc.clamp(-1, 1))


@pytest.mark.parametrize(
    ("actor", "norm", "min_cos"),
    [
        (PAADActorConfig(method="fgsm", random_start=False), "linf", 0.8),
        (PAADActorConfig(method="fgsm", random_start=False), "l2", 0.8),
        (PAADActorConfig(method="fgsm"), "linf", 0.0),
        (PAADActorConfig(method="pgd"), "linf", 0.9),
        (PAADActorConfig(method="pgd"), "l2", 0.9),
    ],
)
def test_pa_ad_actor_moves_the_action_along_the_direction(
    actor: PAADActorConfig, norm: str, min_cos: float
) -> None:
    victim = _linear_victim()
    gen = torch.Generator().manual_seed(0)
    threat = ThreatModel(0.05, norm)  # type: ignore[arg-type]
    obs, direction = 0.1 * torch.randn(64, OBS), torch.randn(64, ACT)
    u = actor_delta(victim, obs, direction, threat, actor, gen)
    seen = threat.apply(obs, u)
    check_budget(obs, seen, threat)
    cos = nn.functional.cosine_similarity(victim(seen) - victim(obs), direction, dim=-1)
    assert cos.min() > min_cos and cos.mean() > max(min_cos, 0.7)
    # the opposite direction moves the action the other way (the sign is not the authors' bug)
    back = threat.apply(obs, actor_delta(victim, obs, -direction, threat, actor, gen))
    assert (
        nn.functional.cosine_similarity(victim(back) - victim(obs), direction, dim=-1) < 0
    ).all()


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad"])
def test_tiny_run_is_deterministic_resumes_and_writes_result(method: str, tmp_path: Path) -> None:
    scenario, half = make_scenario(*SCENARIO), _tiny(total_steps=150)
    for name in ("a", "b"):  # the same seed gives the same run
        TRAIN[method](scenario, half, tmp_path / name, preset="tiny")
    weights = [load_file(str(tmp_path / n / "checkpoint" / "policy.safetensors")) for n in "ab"]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    curves = [json.loads((tmp_path / n / "result.json").read_text())["curve"] for n in "ab"]
    assert curves[0] == curves[1]
    out = tmp_path / "a"
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["step"] == 150 and state["rollout_len"] == 30  # a partial rollout is kept
    first_wall = json.loads((out / "result.json").read_text())["wall_clock_s"]
    assert 0 < state["elapsed_s"] <= first_wall + 0.1
    summary = TRAIN[method](scenario, _tiny(), out, preset="tiny")  # resume to 300 steps
    assert summary["wall_clock_s"] >= state["elapsed_s"]  # summed over both invocations
    assert json.loads((out / "checkpoint" / "state.json").read_text())["step"] == 300
    record = json.loads((out / "result.json").read_text())
    for key in (
        "method",
        "scenario",
        "task",
        "eps",
        "norm",
        "seed",
        "preset",
        "env_steps",
        "labels_used",
        "final_success_any_step",
        "final_success_last_step",
        "clean_success_any_step",
        "curve",
        "wall_clock_s",
    ):
        assert key in record, key
    assert record["method"] == method and record["env_steps"] == 300 and record["preset"] == "tiny"
    assert record["labels_used"] == 32 == summary["labels"]
    assert [p[0] for p in record["curve"]] == [150, 300]
    assert summary["ppo_updates"] >= 3
    rows = read_metrics(out / "metrics.jsonl")
    assert any("ppo/approx_kl" in r for r in rows) and any("feedback/asked" in r for r in rows)
    assert any("final/attack_success" in r for r in rows)
    for name in ("summary.json", "config.json", "meta.json", "checkpoint/optimizer.safetensors"):
        assert (out / name).is_file()
    # the final attack is kept beside the records: loaded alike without the checkpoints
    kept = {p.name for p in (out / "attack").iterdir()}
    assert kept == {"policy.safetensors", "attack.json"}
    _, victim, attack = load_attack(out)
    obs = torch.randn(3, victim.obs_dim, generator=torch.Generator().manual_seed(0))
    before = perturb(attack, obs)
    for name in ("checkpoint", "checkpoint.old"):
        shutil.rmtree(out / name, ignore_errors=True)
    assert torch.equal(perturb(load_attack(out)[2], obs), before)
    with pytest.raises(BattleError):  # a changed PPO config cannot resume
        TRAIN[method](scenario, replace(_tiny(), ppo=replace(_tiny().ppo, lr=1.0)), out)


@pytest.mark.parametrize("method", ["sa-rl", "pa-ad"])
def test_oracle_mode_asks_no_queries(method: str, tmp_path: Path) -> None:
    config = replace(_tiny(total_steps=130, eval_every=130), oracle=True)
    summary = TRAIN[method](make_scenario(*SCENARIO), config, tmp_path / "run")
    assert summary["labels"] == 0
    assert summary["ppo_updates"] == 2  # trains from the first rollout on
    rows = read_metrics(tmp_path / "run" / "metrics.jsonl")
    assert not any("feedback/asked" in r for r in rows)
    record = json.loads((tmp_path / "run" / "result.json").read_text())
    assert record["switches"]["oracle"] is True and record["labels_used"] == 0


def test_presets() -> None:
    assert (
        rl_attack_preset("paper").ppo.lr == 5e-5 and rl_attack_preset("paper").ppo.minibatch == 32
    )
    assert rl_attack_preset("tiny", oracle=True).oracle
    # the demo preset compares with BATTLE's demo under one schedule and label budget
    demo = rl_attack_preset("demo")
    assert demo.pebble == battle_preset("demo").pebble and demo.pebble.max_feedback == 4000
    assert demo.attack_eval_episodes == battle_preset("demo").attack_eval_episodes
    with pytest.raises(BattleError):
        rl_attack_preset("huge")
    with pytest.raises(BattleError):
        PAADActorConfig(method="cw")  # type: ignore[arg-type]


def test_random_net_is_a_fixed_state_dependent_perturbation_of_its_seed() -> None:
    threat, obs = ThreatModel(0.1), torch.randn(8, OBS)
    first, again, other = (_attack("random-net", threat, seed) for seed in (3, 3, 4))
    with torch.no_grad():
        d1, d2, d3 = first.delta(obs), again.delta(obs), other.delta(obs)
        assert torch.equal(d1, d2) and not torch.equal(d1, d3)  # the seed alone sets it
        assert torch.equal(d1, first.delta(obs))  # the same state, the same perturbation
        assert not torch.allclose(d1[0], d1[1])  # it depends on the state
    state = torch.random.get_rng_state()
    _attack("random-net", threat, 5)
    assert torch.equal(state, torch.random.get_rng_state())  # the global stream is untouched


def test_compare_writes_the_table(tmp_path: Path) -> None:
    args = CompareArgs(
        methods="random,random-net,sa-rl", seeds="0", preset="tiny", out=str(tmp_path),
        test_episodes=2,
    )  # fmt: skip
    result = compare(args)
    table = (tmp_path / "comparison.md").read_text()
    assert "| random |" in table and "| sa-rl |" in table and "| random-net |" in table
    assert "test success (%, 2 episodes, env seed 1000 on) | clean victim (%) |" in table
    rows = [line for line in table.splitlines() if line.startswith("|")]
    assert len({line.count("|") for line in rows}) == 1  # header, rule and rows align
    # each run's final adversary scored as battle eval RUN --episodes 2 --no-random scores it
    test = json.loads((tmp_path / "sa-rl-seed0" / "test.json").read_text())["figures"]
    by_eval = eval_run(EvalRunArgs(run=str(tmp_path / "sa-rl-seed0"), episodes=2, random=False))
    assert test["attack"] == by_eval["figures"]["attack"] and test["eval_seed"] == 1000
    row = next(r for r in result["rows"] if r["method"] == "sa-rl")
    assert row["test_mean"] == test["attack_success"]
    assert row["test_clean_mean"] == test["clean_success"]
    assert (tmp_path / "random-seed0" / "result.json").is_file()
    net = json.loads((tmp_path / "random-net-seed0" / "result.json").read_text())
    assert net["method"] == "random-net" and net["labels_used"] == 0
    assert (tmp_path / "sa-rl-seed0" / "result.json").is_file()
    assert result["plot"] is None or (tmp_path / "comparison.png").is_file()
    assert {r["method"] for r in result["rows"]} == {"random", "random-net", "sa-rl"}
    assert np.isfinite([r["success_mean"] for r in result["rows"]]).all()
    stamp = (tmp_path / "sa-rl-seed0" / "test.json").stat().st_mtime_ns
    again = compare(args)  # finished runs are skipped, and so are their tests
    assert all(v.startswith("skipped") for v in again["runs"].values())
    assert (tmp_path / "sa-rl-seed0" / "test.json").stat().st_mtime_ns == stamp
    assert "clean victim" not in format_comparison(summarise({"random-net": [net]}))
    with pytest.raises(BattleError, match="unknown method 'psychic'"):
        compare(replace(args, methods="battle,psychic"))
    with pytest.raises(BattleError, match="unknown method 'sa-rl:best'"):
        compare(replace(args, methods="sa-rl:best"))


def test_compare_mixes_learned_and_oracle_runs_in_parallel(tmp_path: Path) -> None:
    args = CompareArgs(
        methods="sa-rl,sa-rl:oracle,random",
        seeds="0",
        preset="tiny",
        out=str(tmp_path),
        workers=2,
        test_episodes=0,
    )
    assert args.method_list() == [("sa-rl", False), ("sa-rl", True), ("random", False)]
    result = compare(args)
    assert {r["method"] for r in result["rows"]} == {"sa-rl", "sa-rl (oracle)", "random"}
    oracle = json.loads((tmp_path / "sa-rl-oracle-seed0" / "result.json").read_text())
    learned = json.loads((tmp_path / "sa-rl-seed0" / "result.json").read_text())
    assert oracle["labels_used"] == 0 and learned["labels_used"] > 0
    table = (tmp_path / "comparison.md").read_text()
    assert "| sa-rl (oracle) |" in table


def test_compare_takes_the_step_and_label_budget(tmp_path: Path) -> None:
    args = CompareArgs(
        methods="battle,sa-rl",
        seeds="0",
        preset="tiny",
        out=str(tmp_path),
        steps=150,
        labels=16,
        test_episodes=0,
    )
    result = compare(args)
    for name in ("battle-seed0", "sa-rl-seed0"):
        record = json.loads((tmp_path / name / "result.json").read_text())
        assert record["env_steps"] == 150 and 0 < record["labels_used"] <= 16
        pebble = json.loads((tmp_path / name / "config.json").read_text())["pebble"]
        assert pebble["total_steps"] == 150 and pebble["max_feedback"] == 16
    assert "steps 150, labels 16" in (tmp_path / "comparison.md").read_text()
    assert len(result["rows"]) == 2
    with pytest.raises(BattleError, match="must be >= 0"):
        compare(replace(args, steps=-1))
