"""On-policy finishing (``battle refit --rollout-steps``): exact env-step accounting, the
minibatch mixture, and the CLI on the tiny preset."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from battle.attacks.adversary import Adversary
from battle.attacks.onpolicy import collect_states, split
from battle.attacks.refit import RefitConfig, fit_adversary
from battle.attacks.threat import ThreatModel
from battle.cli.main import main
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.victims import ModuleVictim


def test_split_sums_to_the_total_and_differs_by_at_most_one() -> None:
    assert split(10, 3) == [4, 3, 3]
    assert split(30000, 6) == [5000] * 6
    assert split(2, 4) == [1, 1, 0, 0]


def test_collect_states_spends_exactly_the_env_steps_asked() -> None:
    scenario = make_scenario("opposite", "door-unlock")
    obs_dim = scenario.make_env(0).observation_space.shape[0]
    policy = lambda obs: np.zeros(4)  # noqa: E731
    states, episodes = collect_states(scenario, policy, 1100, seed=7)
    assert states.shape == (1100, obs_dim) and states.dtype == np.float32
    assert episodes == 3  # 500 + 500 + 100, the last one cut short
    again, _ = collect_states(scenario, policy, 1100, seed=7)
    assert np.array_equal(states, again)
    with pytest.raises(ValueError):
        collect_states(scenario, policy, 0, seed=7)


def test_fit_adversary_draws_its_share_from_the_extra_states() -> None:
    seen: list[torch.Tensor] = []

    class _Recorder(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            seen.append(obs.detach().clone())
            return torch.zeros(obs.shape[0], 2), torch.full((obs.shape[0], 2), -1.0)

    torch.manual_seed(0)
    adversary = Adversary(3, ThreatModel(eps=0.1), torch.device("cpu"), (8,), 1e-3)
    victim = ModuleVictim(torch.nn.Linear(3, 2), 3, 2, 0.1)
    states = np.zeros((50, 3), dtype=np.float32)
    extra = np.ones((10, 3), dtype=np.float32)
    fit_adversary(
        adversary,
        victim,
        _Recorder(),
        states,
        3,
        8,
        np.random.default_rng(0),
        extra=extra,
        share=0.25,
    )
    assert len(seen) == 3
    for obs in seen:  # 6 replay states (zeros) then 2 on-policy ones (ones)
        assert torch.equal(obs[:, 0], torch.tensor([0.0] * 6 + [1.0] * 2))


def test_rollout_config_refuses_bad_values() -> None:
    for bad in [
        {"rollout_steps": -1},
        {"rollout_share": 1.5},
        {"rollout_steps": 3, "rollout_rounds": 4},
        {"rollout_steps": 3, "rollout_rounds": 0},
    ]:
        with pytest.raises(BattleError):
            RefitConfig(**bad)  # type: ignore[arg-type]


def test_refit_with_rollouts_counts_its_env_steps_and_is_deterministic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    args = ["attack", "--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock"]
    assert main([*args, "--device", "cpu", "--out", str(run), "--no-progress", "--json"]) == 0
    capsys.readouterr()
    results, weights = [], []
    for name in ("a", "b"):
        argv = [
            "refit",
            str(run),
            "--steps",
            "20",
            "--rollout-steps",
            "90",
            "--rollout-rounds",
            "3",
            "--name",
            name,
            "--no-progress",
            "--json",
        ]
        assert main(argv) == 0
        results.append(json.loads(capsys.readouterr().out))
        weights.append((run / name / "adversary.safetensors").read_bytes())
    assert results[0]["selection_env_steps"] == 90
    assert weights[0] == weights[1]
    assert json.loads((run / "a" / "config.json").read_text())["rollout_steps"] == 90
    record = tmp_path / "a.record.json"
    argv = ["eval", str(run), "--refit", "a", "--episodes", "1", "--no-progress", "--no-random"]
    assert main([*argv, "--record", str(record)]) == 0
    trained = json.loads((run / "result.json").read_text())["env_steps"]
    assert json.loads(record.read_text())["env_steps"] == trained + 90  # the rollouts count
