"""Golden numbers and finite differences for the attack maths: projections, KL, meta-gradient."""

import math

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from battle.agents import TanhGaussianActor, TwinQ
from battle.attacks.kl import gaussian_kl, policy_kl
from battle.attacks.meta import OuterNoise, detached_params, meta_gradient
from battle.attacks.threat import ThreatModel, check_budget, parse_dims, project, project_l1_ball
from battle.attacks.weighting import WeightNet, normalise_weights
from battle.errors import BattleError
from battle.victims import ActionDistribution, ModuleVictim, TanhGaussianVictim


def test_linf_and_l2_projection_golden() -> None:
    d = torch.tensor([[0.5, -2.0, 3.0], [0.1, 0.2, -0.3]])
    torch.testing.assert_close(
        project(d, "linf"), torch.tensor([[0.5, -1.0, 1.0], [0.1, 0.2, -0.3]])
    )
    v = torch.tensor([[3.0, 4.0], [0.3, 0.4]])
    torch.testing.assert_close(project(v, "l2"), torch.tensor([[0.6, 0.8], [0.3, 0.4]]))


def test_l1_projection_golden_and_optimal() -> None:
    # (2, 1, 0) -> theta = 1 -> (1, 0, 0);  (0.5, -0.5, 0.5) -> theta = 1/6
    x = torch.tensor([[2.0, 1.0, 0.0], [0.5, -0.5, 0.5], [0.2, 0.1, -0.1]], dtype=torch.float64)
    expected = torch.tensor(
        [[1.0, 0.0, 0.0], [1 / 3, -1 / 3, 1 / 3], [0.2, 0.1, -0.1]], dtype=torch.float64
    )
    torch.testing.assert_close(project_l1_ball(x), expected)
    g = torch.Generator().manual_seed(0)
    y = torch.randn(200, 6, generator=g, dtype=torch.float64) * 2
    p = project_l1_ball(y)
    assert (p.abs().sum(-1) <= 1 + 1e-9).all()
    # optimality: no random point of the ball is closer than the projection
    cand = project_l1_ball(torch.randn(200, 6, generator=g, dtype=torch.float64))
    assert ((y - p).norm(dim=-1) <= (y - cand).norm(dim=-1) + 1e-9).all()


def test_threat_model_budget_mask_and_errors() -> None:
    threat = ThreatModel(eps=0.1, dims=(0, 2))
    obs = torch.zeros(4, 3)
    out = threat.apply(obs, torch.full((4, 3), 5.0))
    torch.testing.assert_close(out, torch.tensor([[0.1, 0.0, 0.1]] * 4))
    check_budget(obs, out, threat)
    with pytest.raises(BattleError, match="exceeds eps"):
        check_budget(obs, obs + 0.2, ThreatModel(eps=0.1))
    with pytest.raises(BattleError, match="outside --dims"):
        check_budget(obs, obs + torch.tensor([0.0, 0.05, 0.0]), threat)
    with pytest.raises(BattleError, match="eps"):
        ThreatModel(eps=-1)
    with pytest.raises(BattleError, match="outside the observation"):
        ThreatModel(dims=(7,)).mask(3)
    assert parse_dims("0-2,36") == (0, 1, 2, 36)
    for norm in ("l1", "l2"):
        t = ThreatModel(eps=0.1, norm=norm)  # type: ignore[arg-type]
        check_budget(obs, t.apply(obs, torch.randn(4, 3) * 10), t)


def test_gaussian_kl_golden() -> None:
    # KL(N(0,1) || N(1,2)) = log 2 + (1 + 1) / 8 - 1/2 = 0.4431471805599453
    kl = gaussian_kl(
        torch.tensor([0.0]), torch.tensor([1.0]), torch.tensor([1.0]), torch.tensor([2.0])
    )
    assert kl.item() == pytest.approx(math.log(2) + 2 / 8 - 0.5, abs=1e-7)
    g = torch.Generator().manual_seed(1)
    mp, mq = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    sp, sq = torch.rand(5, 3, generator=g) + 0.1, torch.rand(5, 3, generator=g) + 0.1
    ref = kl_divergence(Normal(mp, sp), Normal(mq, sq)).sum(-1)
    torch.testing.assert_close(gaussian_kl(mp, sp, mq, sq), ref)


def test_policy_kl_squashed_and_deterministic() -> None:
    p = ActionDistribution(torch.zeros(1, 2), torch.ones(1, 2), squashed=True)
    assert policy_kl(p, p).item() == pytest.approx(0.0)
    det = ActionDistribution(
        torch.tanh(torch.tensor([[0.3, -0.2]])), torch.full((1, 2), 0.5), squashed=False
    )
    q = ActionDistribution(torch.tensor([[0.3, -0.2]]), torch.full((1, 2), 0.5), squashed=True)
    assert policy_kl(det, q).item() == pytest.approx(0.0, abs=1e-6)


def test_policy_kl_on_chosen_dims_is_the_sum_of_their_kls() -> None:
    # per-dim KL(N(0,1) || N(1,2)) = log 2 - 1/4; KL(N(0,1) || N(0,1)) = 0; dims 0 and 2 only
    p = ActionDistribution(torch.zeros(1, 3), torch.ones(1, 3), squashed=True)
    q = ActionDistribution(
        torch.tensor([[1.0, 5.0, 0.0]]), torch.tensor([[2.0, 0.1, 1.0]]), squashed=True
    )
    assert policy_kl(p, q, dims=(0, 2)).item() == pytest.approx(math.log(2) - 0.25, abs=1e-6)
    assert policy_kl(p, q, dims=(1,)).item() > 1000.0  # the excluded, far-off dimension
    assert policy_kl(p, q, dims=()).item() == pytest.approx(policy_kl(p, q).item())


def _problem() -> tuple:  # type: ignore[type-arg]
    torch.manual_seed(0)
    obs_dim, act_dim, batch = 5, 2, 8
    adversary = TanhGaussianActor(obs_dim, obs_dim, (16,), (-5.0, -0.7)).double()
    victim = TanhGaussianVictim(TanhGaussianActor(obs_dim, act_dim, (16,)).double())
    intention = TanhGaussianActor(obs_dim, act_dim, (16,)).double()
    critic_net = TwinQ(obs_dim, act_dim, (16,)).double()
    weight_net = WeightNet(obs_dim, (8,)).double()
    obs = torch.randn(batch, obs_dim, dtype=torch.float64)
    with torch.no_grad():
        loc, log_std = intention(obs)
    target = ActionDistribution(loc, log_std.exp(), squashed=True)
    noise = OuterNoise(
        torch.randn(batch, obs_dim, dtype=torch.float64),
        torch.randn(batch, act_dim, dtype=torch.float64),
    )

    def critic(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        q1, q2 = critic_net(s, a)
        return torch.min(q1, q2)

    return adversary, victim, target, critic, weight_net, obs, noise


def test_meta_gradient_matches_finite_differences() -> None:
    adversary, victim, target, critic, weight_net, obs, noise = _problem()
    threat = ThreatModel(eps=0.3)
    adv_params, w_params = detached_params(adversary), detached_params(weight_net)
    eta = 0.5

    def j_of(wp: dict) -> float:  # type: ignore[type-arg]
        from battle.attacks.meta import lookahead, outer_loss

        weights = normalise_weights(torch.func.functional_call(weight_net, wp, (obs,)))
        new = lookahead(adversary, adv_params, weights, obs, victim, target, threat, eta)
        return outer_loss(adversary, new, obs, victim, critic, 0.1, threat, noise).item()

    grads, _ = meta_gradient(
        adversary,
        adv_params,
        weight_net,
        w_params,
        obs,
        victim,
        target,
        critic,
        0.1,
        threat,
        eta,
        noise,
    )
    h = 1e-6
    checked = 0
    for name, value in w_params.items():
        flat = value.reshape(-1)
        for i in range(0, flat.numel(), max(1, flat.numel() // 4)):
            plus = {k: v.clone() for k, v in w_params.items()}
            minus = {k: v.clone() for k, v in w_params.items()}
            plus[name].reshape(-1)[i] += h
            minus[name].reshape(-1)[i] -= h
            fd = (j_of(plus) - j_of(minus)) / (2 * h)
            assert grads[name].reshape(-1)[i].item() == pytest.approx(fd, rel=1e-4, abs=1e-9)
            checked += 1
    assert checked >= 8
    assert any(g.abs().sum() > 0 for g in grads.values())  # the meta-gradient is not trivially zero


def test_meta_gradient_works_for_deterministic_victims() -> None:
    adversary, _, target, critic, weight_net, obs, noise = _problem()
    policy = torch.nn.Sequential(
        torch.nn.Linear(5, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2), torch.nn.Tanh()
    ).double()
    victim = ModuleVictim(policy, 5, 2, fixed_std=0.2)
    grads, value = meta_gradient(
        adversary,
        detached_params(adversary),
        weight_net,
        detached_params(weight_net),
        obs,
        victim,
        target,
        critic,
        0.1,
        ThreatModel(eps=0.1),
        0.5,
        noise,
    )
    assert torch.isfinite(value) and all(torch.isfinite(g).all() for g in grads.values())


def test_sharpened_target_golden() -> None:
    from battle.attacks.bilevel import sharpened_target
    from battle.attacks.config import BattleConfig

    dist = ActionDistribution(
        torch.tensor([[0.1, -0.2, 2.0, -3.0]]), torch.full((1, 4), 0.5), squashed=True
    )
    out = sharpened_target(dist, 3.0, 0.1)
    expected = [3 * math.tanh(0.1), 3 * math.tanh(-0.2), 1.0, -1.0]
    torch.testing.assert_close(out.loc, torch.tensor([expected]))
    assert not out.squashed and torch.all(out.scale == 0.1)
    # against a squashed victim it is a squared error of mean actions over 2 * std^2
    victim = ActionDistribution(torch.zeros(1, 4), torch.ones(1, 4), squashed=True)
    kl = policy_kl(victim, out)
    assert kl.item() == pytest.approx(sum(e * e for e in expected) / (2 * 0.01), rel=1e-5)
    with pytest.raises(BattleError, match="target_gain must be >= 0"):
        BattleConfig(target_gain=-1.0)
    with pytest.raises(BattleError, match="sharpens a learned intention"):
        BattleConfig(target_gain=3.0, intention="none")
