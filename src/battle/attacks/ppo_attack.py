"""The PPO adversary SA-RL and PA-AD share, its saved settings and optimiser state."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, ClassVar

import torch

from battle.agents.ppo import PPO, PPOConfig
from battle.attacks.threat import Norm, ThreatModel
from battle.errors import BattleError
from battle.utils.checkpoint import (
    config_from_dict,
    load_tensors,
    load_weights,
    read_json,
    save_tensors,
    save_weights,
    write_json,
)
from battle.victims import Victim


class PPOAttack:
    """A PPO policy over the clean state whose action a method turns into a perturbation.

    Subclasses set :attr:`method`, :meth:`action_size` and :meth:`delta_from_action`; the
    rest (sampling, the Attack protocol, saving and loading) is shared.
    """

    method: ClassVar[str] = ""
    POLICY_FILE: ClassVar[str] = "policy.safetensors"
    SETTINGS_FILE: ClassVar[str] = "attack.json"

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        threat: ThreatModel,
        ppo: PPOConfig,
        device: torch.device,
        seed: int = 0,
    ) -> None:
        self.obs_dim, self.act_dim, self.threat, self.device = obs_dim, act_dim, threat, device
        self.ppo_config, self.seed = ppo, seed
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.ppo = PPO(obs_dim, self.action_size(obs_dim, act_dim), ppo, device, self.generator)

    @staticmethod
    def action_size(obs_dim: int, act_dim: int) -> int:
        """Size of the PPO policy's action."""
        raise NotImplementedError

    def delta_from_action(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Delta (for the threat model) at clean ``obs`` for PPO action ``action``."""
        raise NotImplementedError

    def reseed(self, seed: int) -> None:
        """Restart the attack's random stream (policy sampling, actor noise)."""
        self.generator.manual_seed(seed)

    def policy_action(self, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """The PPO policy's mean action, or a sample of it."""
        with torch.no_grad():
            loc, log_std = self.ppo.policy.dist_params(obs.to(self.device, torch.float32))
            if deterministic:
                return loc
            noise = torch.randn(loc.shape, generator=self.generator, device=self.device)
            return loc + noise * log_std.exp()

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """Delta at ``obs``: the method applied to the (mean or sampled) PPO action."""
        x = obs.to(self.device, torch.float32)
        return self.delta_from_action(x, self.policy_action(x, deterministic)).to(obs.dtype)

    def settings(self) -> dict[str, Any]:
        """What :meth:`save` records besides the weights (subclasses add theirs)."""
        return {
            "method": self.method,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "threat": asdict(self.threat),
            "ppo": asdict(self.ppo_config),
            "seed": self.seed,
        }

    def save(self, folder: Path) -> None:
        """Write the policy (safetensors) and ``attack.json`` into ``folder``."""
        folder.mkdir(parents=True, exist_ok=True)
        save_weights(folder / self.POLICY_FILE, self.ppo.policy)
        write_json(folder / self.SETTINGS_FILE, self.settings())

    def load(self, folder: Path) -> None:
        """Read the policy weights :meth:`save` wrote."""
        load_weights(folder / self.POLICY_FILE, self.ppo.policy)


def read_attack_settings(folder: Path, method: str) -> dict[str, Any]:
    """``attack.json`` of a saved attack, with the threat model and PPO config rebuilt."""
    settings = read_json(folder / PPOAttack.SETTINGS_FILE)
    if settings.get("method") != method:
        raise BattleError(f"{folder} holds a {settings.get('method')!r} attack, not {method!r}")
    threat = dict(settings["threat"])
    norm: Norm = threat["norm"]
    settings["threat"] = ThreatModel(float(threat["eps"]), norm, tuple(threat["dims"]))
    settings["ppo"] = config_from_dict(PPOConfig, settings["ppo"], f"{folder} ppo")
    return settings


AttackFactory = Callable[[int, int, Victim, torch.device, int], PPOAttack]
"""``(obs_dim, act_dim, victim, device, seed) -> attack`` of one method."""


# --- optimiser state as safetensors --------------------------------------------------------


def save_optimizer(path: Path, opt: torch.optim.Optimizer) -> None:
    """Adam's per-parameter state as flat safetensors (``<index>.<name>``)."""
    tensors: dict[str, torch.Tensor] = {}
    for idx, state in opt.state_dict()["state"].items():
        for name, value in state.items():
            t = value if isinstance(value, torch.Tensor) else torch.tensor(float(value))
            tensors[f"{idx}.{name}"] = t.detach().cpu().contiguous()
    save_tensors(path, tensors)


def load_optimizer(path: Path, opt: torch.optim.Optimizer) -> None:
    """Read what :func:`save_optimizer` wrote into an optimiser of the same parameters."""
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in load_tensors(path).items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    full = opt.state_dict()
    full["state"] = state
    opt.load_state_dict(full)
