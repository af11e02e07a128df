"""Victim interface, victim folders, the zoo and the Stable-Baselines3 import."""

import json
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from battle.agents import TanhGaussianActor
from battle.errors import BattleError
from battle.victims import (
    ModuleVictim,
    TanhGaussianVictim,
    check_fits,
    load_victim,
    save_victim_actor,
)
from battle.victims.sb3 import actor_from_sb3, read_sb3_policy


def test_module_victim_is_frozen_and_differentiable_in_obs() -> None:
    policy = torch.nn.Sequential(
        torch.nn.Linear(39, 16), torch.nn.ReLU(), torch.nn.Linear(16, 4), torch.nn.Tanh()
    )
    victim = ModuleVictim(policy, obs_dim=39, act_dim=4, fixed_std=0.2)
    obs = torch.randn(5, 39, requires_grad=True)
    victim(obs).sum().backward()
    assert obs.grad is not None and obs.grad.abs().sum() > 0
    assert all(p.grad is None and not p.requires_grad for p in victim.parameters())
    dist = victim.distribution(obs)
    assert not dist.squashed and torch.all(dist.scale == 0.2)
    assert victim.act(np.zeros(39)).shape == (4,)
    with pytest.raises(BattleError):
        ModuleVictim(policy, 39, 4, fixed_std=0.0)


def test_check_fits_names_both_sizes() -> None:
    victim = TanhGaussianVictim(TanhGaussianActor(10, 2, (8,)))
    check_fits(victim, 10, 2)
    with pytest.raises(BattleError, match="takes 10 observations .* has 39 and 4"):
        check_fits(victim, 39, 4)


def test_victim_folder_round_trip(tmp_path: Path) -> None:
    actor = TanhGaussianActor(39, 4, (32, 32))
    save_victim_actor(tmp_path / "v", actor, "faucet-open", seed=3)
    loaded = load_victim(str(tmp_path / "v"))
    obs = torch.randn(6, 39)
    torch.testing.assert_close(loaded(obs), actor.deterministic(obs), rtol=0, atol=0)
    meta = json.loads((tmp_path / "v" / "meta.json").read_text())
    assert meta["seed"] == 3 and "torch" in meta["versions"]
    assert meta["torch_threads"] == torch.get_num_threads()


def test_missing_and_corrupt_victims_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BattleError, match="no victim"):
        load_victim(str(tmp_path / "nothing"))
    folder = tmp_path / "v"
    save_victim_actor(folder, TanhGaussianActor(39, 4, (8,)), None, None)
    (folder / "actor.safetensors").write_bytes(b"garbage")
    with pytest.raises(BattleError, match="corrupt checkpoint"):
        load_victim(str(folder))
    (folder / "config.json").write_text("{not json")
    with pytest.raises(BattleError, match="corrupt JSON"):
        load_victim(str(folder))
    with pytest.raises(BattleError, match="wrap a plain nn.Module"):
        load_victim(torch.nn.Linear(3, 3))


def _sb3_model(algo: str, path: Path) -> object:
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make("MountainCarContinuous-v0")  # actions already in [-1, 1]
    cls = {"sac": sb3.SAC, "td3": sb3.TD3}[algo]
    model = cls("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, seed=0)
    model.save(path)
    return model


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_sb3_import_reproduces_actions(tmp_path: Path, algo: str) -> None:
    model = _sb3_model(algo, tmp_path / "model.zip")
    actor = actor_from_sb3(read_sb3_policy(tmp_path / "model.zip"))
    victim = TanhGaussianVictim(actor)
    obs = np.random.default_rng(0).normal(size=(16, 2)).astype(np.float32)
    theirs, _ = model.predict(obs, deterministic=True)  # type: ignore[attr-defined]
    np.testing.assert_allclose(victim.act(obs), theirs, atol=1e-6)
    if algo == "sac":  # the distribution is exact too
        loc, log_std = model.policy.actor.get_action_dist_params(torch.as_tensor(obs))[:2]  # type: ignore[attr-defined]
        dist = victim.distribution(torch.as_tensor(obs))
        torch.testing.assert_close(dist.loc, loc)
        torch.testing.assert_close(dist.scale, log_std.exp())


def test_sb3_import_refuses_non_models(tmp_path: Path) -> None:
    (tmp_path / "x.zip").write_bytes(b"not a zip")
    with pytest.raises(BattleError, match="not a zip"):
        read_sb3_policy(tmp_path / "x.zip")
    with zipfile.ZipFile(tmp_path / "y.zip", "w") as zf:
        zf.writestr("data", "{}")
    with pytest.raises(BattleError, match="no policy.pth"):
        read_sb3_policy(tmp_path / "y.zip")


def test_sb3_import_never_unpickles_code(tmp_path: Path) -> None:
    """A policy.pth holding a pickled object (not plain tensors) is refused."""
    import io
    import pickle

    class Boom:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (print, ("unpickled!",))

    buf = io.BytesIO()
    pickle.dump({"actor.mu.weight": Boom()}, buf)
    with zipfile.ZipFile(tmp_path / "evil.zip", "w") as zf:
        zf.writestr("policy.pth", buf.getvalue())
    with pytest.raises(BattleError, match="plain weights"):
        read_sb3_policy(tmp_path / "evil.zip")


def _killed_victim_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, checkpoint_every: int
) -> tuple[Any, Path]:
    """A tiny 100-step victim training killed just before its victim is written."""
    import battle.victims.store as store
    from battle.victims.train import preset, train_victim

    config = preset(
        "tiny", task="drawer-close", sac_steps=100, checkpoint_every=checkpoint_every, device="cpu"
    )
    out = tmp_path / "v"

    def killed(*_: object, **__: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(store, "save_victim_actor", killed)
    with pytest.raises(KeyboardInterrupt):
        train_victim(config, out, show_progress=False, log_every=10)
    return config, out


def test_victim_training_resumes_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from battle.victims.train import train_victim

    config, out = _killed_victim_training(tmp_path, monkeypatch, checkpoint_every=60)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["step"] == 60 and state["updates"] > 0
    assert (out / "checkpoint" / "demos.safetensors").is_file()
    with pytest.raises(BattleError, match="different victim training"):
        train_victim(replace(config, seed=1), out, show_progress=False)
    monkeypatch.undo()
    train_victim(config, out, show_progress=False, log_every=10)
    assert (out / "actor.safetensors").is_file() and not (out / "checkpoint").exists()
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "resume/step" in r] == [60]
    sac_steps = [r["step"] for r in rows if "sac/q" in r]
    assert sac_steps == list(range(10, 101, 10))


def test_victim_training_can_finish_early_or_go_longer_from_a_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from battle.victims.train import train_victim

    config, out = _killed_victim_training(tmp_path, monkeypatch, checkpoint_every=40)
    assert json.loads((out / "checkpoint" / "state.json").read_text())["step"] == 80
    with pytest.raises(BattleError, match="past --sac-steps 60"):
        train_victim(replace(config, sac_steps=60), out, show_progress=False)
    monkeypatch.undo()
    summary = train_victim(replace(config, sac_steps=80), out, show_progress=False, log_every=10)
    demo_steps = config.demo_episodes * config.demo_steps
    assert summary["env_steps"] == demo_steps + 80 and (out / "actor.safetensors").is_file()
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert max(r["step"] for r in rows) == 80
    held = json.loads((out / "train_config.json").read_text())
    assert held["sac_steps"] == 80
