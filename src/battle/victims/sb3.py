"""Import Stable-Baselines3 SAC and TD3 actors as victims, without unpickling anything.

An SB3 model file is a zip. Its ``policy.pth`` is a plain state dict, read here with
``torch.load(weights_only=True)``; the actor is rebuilt from the weight shapes alone. The
zip's ``data`` (pickled spaces and schedules) is never unpickled.

* SAC: ``actor.latent_pi.*`` (Linear/ReLU trunk), ``actor.mu``, ``actor.log_std`` (log std
  clipped to [-20, 2]) map onto :class:`~battle.agents.networks.TanhGaussianActor` with
  ``log_std_mode="clip"``, so both its action and its distribution are exact.
* TD3: ``actor.mu.*`` (Linear/ReLU ..., Linear, Tanh) maps onto the trunk and mean head;
  a deterministic policy has no std, so the victim gets a fixed pre-tanh std
  (``td3_std``, default 0.1).

Hidden activations are assumed ReLU (SB3's default for both); pass ``activation`` if the
model was trained with another.
"""

from __future__ import annotations

import io
import math
import re
import warnings
import zipfile
from pathlib import Path

import torch

from battle.agents.networks import TanhGaussianActor
from battle.errors import BattleError


def read_sb3_policy(path: Path) -> dict[str, torch.Tensor]:
    """The ``policy.pth`` state dict of an SB3 model zip (weights only)."""
    if not path.is_file():
        raise BattleError(f"no such model file {path}")
    try:
        with zipfile.ZipFile(path) as zf:
            if "policy.pth" not in zf.namelist():
                raise BattleError(f"{path} has no policy.pth: not a Stable-Baselines3 model file")
            raw = zf.read("policy.pth")
    except zipfile.BadZipFile:
        raise BattleError(f"{path} is not a zip file (Stable-Baselines3 models are zips)") from None
    state = load_plain_weights(raw, f"{path}: policy.pth")
    if not isinstance(state, dict):
        raise BattleError(f"{path}: policy.pth is not a state dict")
    return state


def load_plain_weights(raw: bytes, what: str) -> object:
    """``torch.load(weights_only=True)`` of ``raw``; a file it refuses is one line: a pickle
    that would run code (a global it names), or not a weights file at all."""
    try:
        with warnings.catch_warnings():  # e.g. its note on the pickle protocol
            warnings.simplefilter("ignore")
            return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for refused or corrupt pickles
        text = str(exc)
        code = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        if code:
            raise BattleError(
                f"{what} holds code (a pickle that calls {code.group(1)}), not plain weights: "
                "refused, since loading it would run that code"
            ) from None
        why = re.search(r"WeightsUnpickler error:\s*(.+?)\s*(?:\n\n|$)", text, re.S)
        detail = " ".join((why.group(1) if why else text).split())[:200]
        raise BattleError(f"{what} is not a plain weights file ({detail})") from None


def _linears(
    state: dict[str, torch.Tensor], prefix: str
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    pattern = re.compile(re.escape(prefix) + r"\.(\d+)\.weight$")
    idx = sorted(int(m.group(1)) for k in state if (m := pattern.match(k)))
    return [(state[f"{prefix}.{i}.weight"], state[f"{prefix}.{i}.bias"]) for i in idx]


def detect_algo(state: dict[str, torch.Tensor]) -> str:
    """``sac`` or ``td3`` from the key names of the policy state dict."""
    if "actor.log_std.weight" in state and "actor.mu.weight" in state:
        return "sac"
    if any(k.startswith("actor.mu.0.") for k in state):
        return "td3"
    raise BattleError("policy.pth holds neither an SB3 SAC nor a TD3 actor (no actor.mu weights)")


def actor_from_sb3(state: dict[str, torch.Tensor], td3_std: float = 0.1) -> TanhGaussianActor:
    """Rebuild the actor of an SB3 SAC or TD3 policy state dict."""
    if any(k.startswith("actor.features_extractor.") for k in state):
        raise BattleError(
            "the policy has a learned feature extractor; only MLP policies on vectors import"
        )
    algo = detect_algo(state)
    if algo == "sac":
        trunk = _linears(state, "actor.latent_pi")
        mean = (state["actor.mu.weight"], state["actor.mu.bias"])
        log_std = (state["actor.log_std.weight"], state["actor.log_std.bias"])
    else:
        layers = _linears(state, "actor.mu")
        trunk, mean = layers[:-1], layers[-1]
        log_std = (torch.zeros_like(mean[0]), torch.full_like(mean[1], math.log(td3_std)))
    if not trunk:
        raise BattleError("the actor has no hidden layer")
    hidden = tuple(w.shape[0] for w, _ in trunk)
    obs_dim, act_dim = trunk[0][0].shape[1], mean[0].shape[0]
    actor = TanhGaussianActor(obs_dim, act_dim, hidden, (-20.0, 2.0), log_std_mode="clip")
    linears = [m for m in actor.trunk if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for layer, (w, b) in zip(linears, trunk, strict=True):
            if layer.weight.shape != w.shape:
                raise BattleError(f"unexpected layer shape {tuple(w.shape)} in the SB3 actor")
            layer.weight.copy_(w)
            layer.bias.copy_(b)
        for layer, (w, b) in ((actor.mean, mean), (actor.log_std, log_std)):
            layer.weight.copy_(w)
            layer.bias.copy_(b)
    return actor
