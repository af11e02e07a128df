"""PPO: GAE against hand-computed values, update shapes and a learning sanity check."""

import numpy as np
import pytest
import torch

from battle.agents.ppo import PPO, PPOConfig, Rollout, gae


def test_gae_hand_computed() -> None:
    # gamma = 0.5, lambda = 0.5, values 1, 2, 3, next values 2, 3, 10; step 2 is terminal.
    r = np.array([1.0, 0.0, 2.0])
    v = np.array([1.0, 2.0, 3.0])
    nv = np.array([2.0, 3.0, 10.0])
    term = np.array([0.0, 0.0, 1.0])
    adv, ret = gae(r, v, nv, term, term, gamma=0.5, lam=0.5)
    # deltas: 1 + 1 - 1 = 1;  0 + 1.5 - 2 = -0.5;  2 + 0 - 3 = -1
    # A2 = -1;  A1 = -0.5 + 0.25 * -1 = -0.75;  A0 = 1 + 0.25 * -0.75 = 0.8125
    np.testing.assert_allclose(adv, [0.8125, -0.75, -1.0])
    np.testing.assert_allclose(ret, adv + v)


def test_gae_truncation_bootstraps_but_stops_recursion() -> None:
    r = np.array([0.0, 0.0])
    v = np.array([0.0, 0.0])
    nv = np.array([1.0, 4.0])
    end = np.array([1.0, 0.0])  # step 0 truncated (not terminated): bootstrap from V = 1
    adv, _ = gae(r, v, nv, np.zeros(2), end, gamma=0.5, lam=1.0)
    np.testing.assert_allclose(adv, [0.5, 2.0])


def test_ppo_increases_reward_on_a_bandit() -> None:
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    config = PPOConfig(
        hidden=(16,), lr=3e-3, rollout_steps=256, minibatch=64, epochs=4, target_kl=1.0
    )
    ppo = PPO(1, 1, config, torch.device("cpu"), torch.Generator().manual_seed(0))
    before = ppo.act(np.zeros(1), deterministic=True)[0][0]
    for _ in range(15):
        acts, logps, vals = zip(*(ppo.act(np.zeros(1)) for _ in range(256)), strict=True)
        a = np.array(acts)
        rew = -((a[:, 0] - 1.0) ** 2)
        ones = np.ones(256)
        stats = ppo.update(
            Rollout(
                np.zeros((256, 1)),
                a,
                np.array(logps),
                rew,
                np.array(vals),
                np.zeros(256),
                ones,
                ones,
            ),
            rng,
        )
    after = ppo.act(np.zeros(1), deterministic=True)[0][0]
    assert abs(after - 1.0) < abs(before - 1.0) - 0.3
    assert np.isfinite(list(stats.values())).all()


def test_ppo_config_errors() -> None:
    from battle.errors import BattleError

    with pytest.raises(BattleError):
        PPOConfig(minibatch=0)
