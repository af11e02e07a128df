"""SAC: maths of the tanh-Gaussian, update shapes, it learns, save/load, determinism."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from battle.agents import SAC, ReplayBuffer, SACConfig, TanhGaussianActor
from battle.agents.networks import TwinQ, polyak_, tanh_log_det_jacobian
from battle.agents.sac import SAC_PRESETS
from battle.errors import BattleError

TINY = SAC_PRESETS["tiny"]


def test_tanh_log_det_golden() -> None:
    u = torch.tensor([0.0, 1.0, -3.0, 20.0], dtype=torch.float64)
    expected = torch.log(1 - torch.tanh(u[:3]) ** 2)
    torch.testing.assert_close(tanh_log_det_jacobian(u)[:3], expected)
    assert torch.isfinite(tanh_log_det_jacobian(u)).all()  # stable where tanh saturates
    assert tanh_log_det_jacobian(torch.tensor(0.0)).item() == 0.0


def test_actor_log_prob_matches_torch_distributions() -> None:
    torch.manual_seed(0)
    actor = TanhGaussianActor(5, 3, (16, 16)).double()
    obs = torch.randn(7, 5, dtype=torch.float64)
    gen = torch.Generator().manual_seed(1)
    action, logp = actor.sample(obs, gen)
    loc, log_std = actor(obs)
    dist = TransformedDistribution(Normal(loc, log_std.exp()), [TanhTransform()])
    torch.testing.assert_close(
        logp, dist.log_prob(action.clamp(-1 + 1e-12, 1 - 1e-12)).sum(-1), rtol=1e-6, atol=1e-6
    )
    assert action.abs().max() < 1


def test_log_std_bounds_respected_in_both_modes() -> None:
    for mode in ("squash", "clip"):
        actor = TanhGaussianActor(4, 2, (8,), (-5.0, 2.0), log_std_mode=mode)
        with torch.no_grad():
            actor.log_std.bias.fill_(100.0)
        _, log_std = actor(torch.zeros(3, 4))
        assert log_std.max() <= 2.0 + 1e-6
    with pytest.raises(ValueError):
        TanhGaussianActor(4, 2, (8,), log_std_mode="free")


def test_buffer_ring_and_sample_shapes(rng: np.random.Generator) -> None:
    buf = ReplayBuffer(3, 2, capacity=4)
    for i in range(6):
        buf.add(np.full(3, i), np.zeros(2), float(i), np.full(3, i + 1), terminated=(i == 5))
    assert len(buf) == 4 and buf.full
    assert sorted(buf.rew.tolist()) == [2.0, 3.0, 4.0, 5.0]
    batch = buf.sample(10, rng, torch.device("cpu"))
    assert batch.obs.shape == (10, 3) and batch.act.shape == (10, 2) and batch.rew.shape == (10,)
    assert set(batch.not_done.tolist()) <= {0.0, 1.0}
    with pytest.raises(ValueError):
        ReplayBuffer(3, 2, 4).sample(1, rng, torch.device("cpu"))


def test_replay_buffer_save_load_keeps_order_extras_and_newest(tmp_path: Path) -> None:
    buf = ReplayBuffer(3, 2, capacity=4)
    for i in range(6):  # wraps: slots hold transitions 4, 5, 2, 3
        buf.add(np.full(3, i), np.full(2, -i), float(i), np.full(3, i + 1), terminated=i == 5)
    extra = buf.rew[:, None] * 10  # a per-slot array indexed like the buffer
    buf.save(tmp_path / "replay.safetensors", {"extra": extra})
    bigger = ReplayBuffer(3, 2, capacity=10)
    rows = bigger.load(tmp_path / "replay.safetensors")
    assert len(bigger) == 4 and bigger.pos == 4 and not bigger.full
    np.testing.assert_array_equal(bigger.rew[:4], [2, 3, 4, 5])  # oldest first
    np.testing.assert_array_equal(bigger.not_done[:4], [1, 1, 1, 0])
    np.testing.assert_array_equal(bigger.next_obs[:4, 0], [3, 4, 5, 6])
    np.testing.assert_array_equal(rows["extra"][:, 0], [20, 30, 40, 50])
    smaller = ReplayBuffer(3, 2, capacity=2)
    rows = smaller.load(tmp_path / "replay.safetensors")
    assert len(smaller) == 2 and smaller.full and smaller.pos == 0
    np.testing.assert_array_equal(smaller.rew, [4, 5])  # the newest kept
    np.testing.assert_array_equal(rows["extra"][:, 0], [40, 50])
    with pytest.raises(BattleError, match="holds obs"):
        ReplayBuffer(4, 2, 4).load(tmp_path / "replay.safetensors")
    (tmp_path / "bad.safetensors").write_bytes(b"not a file")
    with pytest.raises(BattleError, match="corrupt replay buffer"):
        buf.load(tmp_path / "bad.safetensors")
    with pytest.raises(ValueError, match="one row per slot"):
        buf.save(tmp_path / "x.safetensors", {"extra": extra[:2]})


def test_sac_update_shapes_and_metrics(rng: np.random.Generator) -> None:
    agent = SAC(6, 2, TINY, torch.device("cpu"), torch.Generator().manual_seed(0))
    buf = ReplayBuffer(6, 2, 100)
    for _ in range(50):
        buf.add(rng.normal(size=6), rng.uniform(-1, 1, 2), 1.0, rng.normal(size=6), False)
    metrics = agent.update(buf.sample(32, rng, agent.device))
    assert {"critic_loss", "actor_loss", "alpha", "entropy", "q"} <= set(metrics)
    assert all(np.isfinite(v) for v in metrics.values())
    assert agent.act(rng.normal(size=(5, 6))).shape == (5, 2)
    assert agent.act(rng.normal(size=6), deterministic=True).shape == (2,)


def test_layer_norm_critic_normalises_hidden_features_and_round_trips(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    config = replace(TINY, critic_layer_norm=True)
    agent = SAC(6, 2, config, torch.device("cpu"), torch.Generator().manual_seed(0))
    norms = [m for m in agent.critic.q1 if isinstance(m, torch.nn.LayerNorm)]
    assert len(norms) == len(config.hidden)
    x = torch.randn(64, 8) * 50.0 + 7.0  # far from unit scale
    features = agent.critic.q1[1](agent.critic.q1[0](x))  # Linear -> LayerNorm
    torch.testing.assert_close(features.mean(-1), torch.zeros(64), atol=1e-5, rtol=0)
    torch.testing.assert_close(features.std(-1, unbiased=False), torch.ones(64), atol=1e-3, rtol=0)
    buf = ReplayBuffer(6, 2, 100)
    for _ in range(50):
        buf.add(rng.normal(size=6), rng.uniform(-1, 1, 2), 1.0, rng.normal(size=6), False)
    agent.update(buf.sample(32, rng, agent.device))
    agent.reset_critic()
    assert any(isinstance(m, torch.nn.LayerNorm) for m in agent.critic.q2)
    agent.save(tmp_path)
    other = SAC(6, 2, config, torch.device("cpu"))
    other.load(tmp_path)
    s, a = torch.randn(5, 6), torch.rand(5, 2) * 2 - 1
    torch.testing.assert_close(other.critic(s, a), agent.critic(s, a), rtol=0, atol=0)
    plain = SAC(6, 2, TINY, torch.device("cpu"))
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in plain.critic.q1)


def test_invalid_config_is_a_clear_error() -> None:
    with pytest.raises(BattleError, match="gamma"):
        SACConfig(gamma=1.5)
    with pytest.raises(BattleError, match="actor_lr"):
        SACConfig(actor_lr=0.0)


def _bandit_run(seed: int, updates: int) -> SAC:
    """One-step bandit: reward -(a - 0.5)^2 on a constant state, terminal every step."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    config = SACConfig(
        hidden=(32, 32),
        actor_lr=3e-3,
        critic_lr=3e-3,
        alpha_lr=3e-3,
        batch_size=64,
        init_temperature=0.01,
        target_entropy=-3.0,
    )
    agent = SAC(1, 1, config, torch.device("cpu"), torch.Generator().manual_seed(seed))
    buf = ReplayBuffer(1, 1, 5000)
    obs = np.zeros(1)
    for _ in range(updates):
        a = agent.act(obs)
        buf.add(obs, a, -float((a[0] - 0.5) ** 2), obs, terminated=True)
        agent.update(buf.sample(64, rng, agent.device))
    return agent


def test_sac_learns_a_bandit() -> None:
    agent = _bandit_run(seed=0, updates=400)
    assert abs(agent.act(np.zeros(1), deterministic=True)[0] - 0.5) < 0.1


def test_same_seed_same_run() -> None:
    a, b = _bandit_run(3, 30), _bandit_run(3, 30)
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)


def test_save_load_round_trip_gives_identical_actions(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    agent = _bandit_run(1, 20)
    agent.save(tmp_path)
    other = SAC(1, 1, agent.config, torch.device("cpu"))
    other.load(tmp_path)
    obs = rng.normal(size=(8, 1))
    np.testing.assert_array_equal(agent.act(obs, True), other.act(obs, True))
    assert float(other.alpha) == pytest.approx(float(agent.alpha))
    wrong = SAC(2, 1, agent.config, torch.device("cpu"))
    with pytest.raises(BattleError, match="shape"):
        wrong.load(tmp_path)


def test_polyak_moves_each_parameter_tau_of_the_way() -> None:
    target, source = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    torch.nn.init.zeros_(target.weight), torch.nn.init.zeros_(target.bias)
    torch.nn.init.ones_(source.weight), torch.nn.init.constant_(source.bias, -2.0)
    polyak_(target, source, 0.25)
    polyak_(target, source, 0.25)  # 1 - 0.75^2 of the way
    torch.testing.assert_close(target.weight, torch.full((1, 2), 0.4375))
    torch.testing.assert_close(target.bias, torch.tensor([-0.875]))
    assert source.weight.eq(1.0).all()  # the source is untouched


def test_polyak_is_bit_identical_to_a_lerp_per_tensor() -> None:
    torch.manual_seed(0)
    source = TwinQ(6, 2, (16, 16), layer_norm=True)
    target, reference = TwinQ(6, 2, (16, 16), layer_norm=True), TwinQ(6, 2, (16, 16), True)
    reference.load_state_dict(target.state_dict())
    for _ in range(3):
        polyak_(target, source, 0.005)
        with torch.no_grad():
            for p, tp in zip(source.parameters(), reference.parameters(), strict=True):
                tp.lerp_(p, 0.005)
    for a, b in zip(target.parameters(), reference.parameters(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="polyak_"):
        polyak_(torch.nn.Linear(2, 1), source, 0.5)
