"""The finishing phase: ``battle refit RUN`` and ``battle eval RUN --refit`` on the tiny preset."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from battle.attacks.adversary import Adversary
from battle.attacks.refit import RefitConfig, fit_adversary, load_refit_config, replay_states
from battle.attacks.saved import load_attack
from battle.attacks.threat import ThreatModel
from battle.cli.main import main
from battle.errors import BattleError
from battle.utils.checkpoint import load_tensors
from battle.victims import ModuleVictim


class _Shifted(torch.nn.Module):
    """An intention the adversary can match: the victim's action at ``s + shift``."""

    def __init__(self, victim: ModuleVictim, shift: torch.Tensor) -> None:
        super().__init__()
        self.victim, self.shift = victim, shift

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        act = self.victim(obs + self.shift).clamp(-0.99, 0.99)
        return torch.atanh(act), torch.full_like(act, -2.0)


def _toy(seed: int) -> tuple[Adversary, ModuleVictim, torch.nn.Module, np.ndarray]:
    torch.manual_seed(seed)
    adversary = Adversary(3, ThreatModel(eps=0.5), torch.device("cpu"), (16, 16), 1e-2)
    victim = ModuleVictim(torch.nn.Linear(3, 2), 3, 2, 0.1)
    actor = _Shifted(victim, torch.tensor([0.3, -0.3, 0.2]))
    states = np.random.default_rng(seed).normal(size=(64, 3)).astype(np.float32)
    return adversary, victim, actor, states


def test_fit_adversary_lowers_the_kl_and_is_deterministic() -> None:
    runs = []
    for _ in range(2):
        adversary, victim, actor, states = _toy(0)
        losses = fit_adversary(adversary, victim, actor, states, 200, 32, np.random.default_rng(1))
        runs.append((losses, adversary.net.state_dict()))
    losses, weights = runs[0]
    assert len(losses) == 200 and np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])
    assert losses == runs[1][0]
    assert all(torch.equal(v, runs[1][1][k]) for k, v in weights.items())


def test_fit_adversary_compares_only_the_loss_dims() -> None:
    first_kl = []
    for dims in (None, (0,), (1,)):
        adversary, victim, actor, states = _toy(0)
        rng = np.random.default_rng(1)
        first_kl.append(fit_adversary(adversary, victim, actor, states, 1, 32, rng, dims)[0])
    full, only0, only1 = first_kl
    assert only0 > 0 and only1 > 0 and only0 + only1 == pytest.approx(full, rel=1e-5)


def test_refit_config_refuses_bad_values() -> None:
    bad_values = [{"steps": 0}, {"victim_std": -1.0}, {"batch": -1}, {"snapshot": -5}]
    bad_values += [{"select": "best"}, {"select_episodes": 0}, {"select_from": -1}]
    bad_values += [{"select_top": 0}, {"select_until": -1}, {"states_until": -1}]
    bad_values += [{"select": "validation", "select_from": 500, "select_until": 400}]
    bad_values += [{"select": "training", "select_until": 400}]
    bad_values += [{"loss_dims": (-1,)}, {"loss_dims": (1, 1)}]
    for bad in bad_values:
        with pytest.raises(BattleError):
            RefitConfig(**bad)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("refit") / "run"
    args = ["attack", "--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock"]
    code = main([*args, "--device", "cpu", "--out", str(run), "--no-progress", "--json"])
    assert code == 0
    return run


def test_refit_writes_an_adversary_that_battle_eval_loads(
    tiny_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    code = main(["refit", str(tiny_run), "--steps", "30", "--no-progress", "--json"])
    result = json.loads(capsys.readouterr().out)
    folder = tiny_run / "refit"
    assert code == 0 and result["refit_folder"] == str(folder)
    assert result["states"] == len(replay_states(tiny_run)) > 0
    assert load_refit_config(folder) == RefitConfig(steps=30)
    assert json.loads((folder / "meta.json").read_text())["method"] == "battle-refit"
    final = load_tensors(tiny_run / "checkpoint" / "adversary.safetensors")
    refit = load_tensors(folder / "adversary.safetensors")
    assert any(not torch.equal(v, final[k]) for k, v in refit.items())
    _, _, adversary = load_attack(tiny_run, folder)
    assert all(torch.equal(v, refit[k]) for k, v in adversary.net.state_dict().items())
    code = main(["refit", str(tiny_run), "--steps", "30", "--name", "again", "--no-progress"])
    again = load_tensors(tiny_run / "again" / "adversary.safetensors")
    assert code == 0 and all(torch.equal(v, refit[k]) for k, v in again.items())
    capsys.readouterr()
    record_file = tiny_run.parent / "refit.record.json"
    eval_args = ["eval", str(tiny_run), "--refit", "refit", "--episodes", "1", "--no-random"]
    code = main([*eval_args, "--json", "--record", str(record_file)])
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert code == 0 and figures["refit"]["folder"] == "refit" and figures["refit"]["steps"] == 30
    saved = json.loads(record_file.read_text())
    assert saved["refit"]["victim_std"] == 0.1 and saved["refit"]["env_steps"] == 0
    assert saved["env_steps"] == json.loads((tiny_run / "result.json").read_text())["env_steps"]
    assert saved["adversary"] == {
        "rule": "refit",
        "folder": "refit",
        "text": "refit (refit, 30 steps from the final adversary)",
    }
    assert json.loads((folder / "config.json").read_text())["schema_version"] == 2
    code = main([*eval_args])
    assert code == 0 and "adversary: refit (refit, 30 steps" in capsys.readouterr().out


def test_refit_select_starts_from_the_best_scored_intention(
    tiny_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.attacks.refit import best_validated, validate_intentions
    from battle.attacks.saved import best_snapshot

    step, _ = best_snapshot(tiny_run, "eval/intention_success")
    capsys.readouterr()
    argv = ["refit", str(tiny_run), "--select", "training", "--steps", "5", "--name", "best"]
    code = main([*argv, "--no-progress", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["source_step"] == step > 0 and result["validation"] == []
    assert json.loads((tiny_run / "best" / "meta.json").read_text())["source_step"] == step
    assert load_refit_config(tiny_run / "best").select == "training"

    rows = validate_intentions(tiny_run, 0, 2, 7)
    assert [r["step"] for r in rows] == sorted(r["step"] for r in rows) and len(rows) >= 1
    assert all(0.0 <= r["success_last"] <= r["success_any"] <= 1.0 for r in rows)
    assert rows == validate_intentions(tiny_run, 0, 2, 7)  # deterministic rollouts
    argv = ["refit", str(tiny_run), "--select", "validation", "--select-episodes", "2"]
    code = main([*argv, "--select-seed", "7", "--steps", "5", "--name", "val", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["validation"] == rows
    assert result["source_step"] == best_validated(rows)
    saved = json.loads((tiny_run / "val" / "selection.json").read_text())
    assert saved == {"picked": best_validated(rows), "validation": rows}


def test_refit_select_attack_keeps_the_best_validated_refit(
    tiny_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.attacks.refit import ranked_steps, validate_intentions

    top = ranked_steps(validate_intentions(tiny_run, 0, 1, 5))[:2]
    capsys.readouterr()
    argv = ["refit", str(tiny_run), "--select", "attack", "--select-top", "2"]
    argv += ["--select-episodes", "1", "--select-seed", "5", "--steps", "5", "--name", "att"]
    assert main([*argv, "--no-progress", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    scored = {
        r["step"]: r["attack_success_last"]
        for r in result["validation"]
        if "attack_success_last" in r
    }
    assert sorted(scored) == sorted(top)
    best = max(scored.values())
    assert result["source_step"] == next(s for s in top if scored[s] == best)
    saved = json.loads((tiny_run / "att" / "selection.json").read_text())
    assert saved["picked"] == result["source_step"]


def test_a_runs_first_steps_are_the_shorter_run_so_refit_can_stop_early(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.attacks.refit import validate_intentions

    short = tmp_path / "short"
    args = ["attack", "--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock"]
    assert main([*args, "--steps", "150", "--device", "cpu", "--out", str(short)]) == 0
    for file in ("adversary.safetensors", "intention_actor.safetensors"):
        a = load_tensors(short / "snapshots" / "step00000150" / file)
        b = load_tensors(tiny_run / "snapshots" / "step00000150" / file)
        assert all(torch.equal(v, b[k]) for k, v in a.items()), file
    np.testing.assert_array_equal(replay_states(short), replay_states(tiny_run, until=150))
    with pytest.raises(BattleError, match="fewer than 1000"):
        replay_states(tiny_run, until=1000)

    rows = validate_intentions(tiny_run, 0, 1, 5, last=150)
    assert [r["step"] for r in rows] == [150]
    assert rows[0]["env_steps"] == 500  # one Meta-World episode
    capsys.readouterr()
    argv = ["refit", str(tiny_run), "--select", "attack", "--select-until", "150"]
    argv += ["--states-until", "150", "--select-episodes", "1", "--select-seed", "5"]
    assert main([*argv, "--steps", "5", "--name", "early", "--no-progress", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["source_step"] == 150 and result["states"] == 150
    assert result["selection_env_steps"] == 2 * 500  # the intention's episode, the attack's
    meta = json.loads((tiny_run / "early" / "meta.json").read_text())
    assert meta["selection_env_steps"] == 1000


def test_best_validated_takes_the_most_successes_latest_on_ties() -> None:
    from battle.attacks.refit import best_validated, ranked_steps

    rows = [
        {"step": 1000, "success_last": 0.5, "success_any": 1.0},
        {"step": 2000, "success_last": 0.8, "success_any": 0.8},
        {"step": 3000, "success_last": 0.8, "success_any": 0.9},
        {"step": 4000, "success_last": 0.1, "success_any": 0.1},
    ]
    assert best_validated(rows) == 3000
    assert ranked_steps(rows) == [3000, 2000, 1000, 4000]


def test_refit_errors_are_one_line(tiny_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = [
        (["refit", str(tiny_run), "--name", "checkpoint"], "plain new name"),
        (["refit", str(tiny_run), "--name", ".."], "plain new name"),
        (["refit", str(tiny_run), "--snapshot", "999999"], "no snapshot at step 999999"),
        (["refit", str(tiny_run), "--loss-dims", "0", "9"], "exceed the 4 actions"),
        (["refit", str(tiny_run), "--snapshot", "1", "--select", "training"], "not both"),
        (
            ["refit", str(tiny_run), "--select", "validation", "--select-from", "99999999"],
            "keeps no snapshot intention",
        ),
        (["refit", str(tiny_run.parent / "missing")], "does not exist"),
        (["refit"], "give the run folder"),
        (["eval", str(tiny_run), "--refit", "nothing"], "is no refit folder"),
        (["eval", str(tiny_run), "--refit", "refit", "--best"], "give one of"),
    ]
    for argv, message in cases:
        assert main([*argv, "--no-progress"]) == 2
        assert message in capsys.readouterr().err
    for retired in (["--intention", "target"], ["--rollout-steps", "100"]):  # options gone
        with pytest.raises(SystemExit):
            main(["refit", str(tiny_run), *retired])
        assert f"unrecognized arguments: {' '.join(retired)}" in capsys.readouterr().err


def test_refit_loss_dims_are_recorded(tiny_run: Path) -> None:
    argv = ["refit", str(tiny_run), "--steps", "5", "--loss-dims", "0", "1", "--name", "arm"]
    assert main([*argv, "--no-progress"]) == 0
    assert load_refit_config(tiny_run / "arm").loss_dims == (0, 1)


def test_refit_and_intention_checks_handle_a_pinned_intention(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.attacks.intentions import LearnedIntention
    from battle.attacks.refit import validate_intentions
    from battle.attacks.saved import load_intention

    run = tmp_path / "pinned"
    args = ["attack", "--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock"]
    args += ["--override", "intention_pinned=3", "--device", "cpu", "--out", str(run)]
    assert main([*args, "--no-progress", "--json"]) == 0
    _, victim, _ = load_attack(run)
    with pytest.raises(BattleError, match="with the victim"):
        load_intention(run, victim.obs_dim, victim.act_dim)
    intention, _ = load_intention(run, victim.obs_dim, victim.act_dim, victim=victim)
    assert isinstance(intention, LearnedIntention) and intention.agent.act_dim == 3
    obs = np.random.default_rng(0).normal(size=(5, victim.obs_dim)).astype(np.float32)
    action = intention.act(obs, deterministic=True)
    assert action.shape == (5, 4)
    np.testing.assert_allclose(action[:, 3], victim.act(obs)[:, 3], rtol=1e-5, atol=1e-6)
    assert intention.actor(torch.as_tensor(obs))[0].shape == (5, 4)
    assert len(validate_intentions(run, 0, 1, 7)) >= 1
    capsys.readouterr()
    argv = ["refit", str(run), "--steps", "5", "--select", "validation", "--select-episodes", "1"]
    assert main([*argv, "--no-progress", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["refit_folder"] == str(run / "refit")
