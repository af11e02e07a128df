"""Decision Transformer victims: act with memory, save and load them (training: dt_train).

The model is ``transformers.DecisionTransformerModel`` (Chen et al. 2021, as in the
Hugging Face port): tokens (return-to-go, state, action) per step, a causal GPT-2 over the
last ``K`` steps, the action read at the current state's token. :class:`DTVictim` is a
:class:`~battle.victims.memory.MemoryVictim`: its context holds the states it saw (perturbed,
under attack), the actions taken and the return-to-go, which starts at the target return and
drops by each reward received.

A DT folder is in the Hugging Face layout (``config.json`` + ``model.safetensors``) plus
``normalisation.safetensors`` (state mean and std) and a ``battle`` section in
``config.json`` (context, return scale, target return); nothing is unpickled.
:func:`load_hf_checkpoint` reads a public checkpoint in that layout (``model.safetensors`` or
``pytorch_model.bin``, read with ``weights_only=True``) given the state mean/std its
training data had. Needs the ``dt`` extra (``pip install 'battle[dt]'``).
"""

from __future__ import annotations

import inspect
from collections import deque
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

from battle.errors import BattleError
from battle.utils.checkpoint import (
    load_tensors,
    read_json,
    save_arrays,
    save_weights,
    write_json,
    write_meta,
)
from battle.victims.memory import Context, MemoryVictim

NORMALISATION = "normalisation.safetensors"
OLD_GPT2_BUFFERS = (".attn.bias", ".attn.masked_bias")
"""Causal-mask buffers older transformers versions saved with GPT-2 weights (ignored)."""


def _cache_kwarg(encoder: Any) -> str:
    """The encoder's name for its key/value cache (``cache`` since transformers 5.x renamed
    it, ``past_key_values`` before); the model output's field has the same name."""
    params = inspect.signature(encoder.forward).parameters
    return "cache" if "cache" in params else "past_key_values"


def check_context(context: Any) -> int:
    """A context length is a whole number of steps >= 1 (1: the current state only)."""
    if isinstance(context, bool) or not isinstance(context, int) or context < 1:
        raise BattleError(f"context length must be a whole number >= 1, got {context!r}")
    return context


def require_transformers() -> Any:
    try:
        import transformers
    except ImportError:
        raise BattleError(
            "Decision Transformers need transformers: pip install 'battle[dt]'"
        ) from None
    return transformers


class DTVictim(MemoryVictim):
    """A Decision Transformer as a frozen victim with memory."""

    model: Any
    """The ``transformers.DecisionTransformerModel``."""
    state_mean: torch.Tensor
    """Mean of the training states (buffer); the model sees ``(s - mean) / std``."""
    state_std: torch.Tensor
    """Their std (plus 1e-6)."""

    def __init__(
        self,
        model: Any,
        state_mean: np.ndarray,
        state_std: np.ndarray,
        context: int,
        target_return: float,
        rtg_scale: float = 1000.0,
        fixed_std: float = 0.1,
    ) -> None:
        super().__init__()
        cfg = model.config
        self.model = model
        self.obs_dim, self.act_dim = int(cfg.state_dim), int(cfg.act_dim)
        self.context_length = check_context(context)
        self.max_ep_len = int(cfg.max_ep_len)
        if 3 * context > int(cfg.n_positions):
            raise BattleError(
                f"context {context} needs {3 * context} positions; the model has "
                f"{cfg.n_positions} (context <= {int(cfg.n_positions) // 3})"
            )
        mean = np.asarray(state_mean, dtype=np.float32).reshape(-1)
        std = np.asarray(state_std, dtype=np.float32).reshape(-1)
        for name, value in (("state mean", mean), ("state std", std)):
            if value.shape != (self.obs_dim,) or not np.isfinite(value).all():
                raise BattleError(
                    f"{name} has {value.size} finite values expected {self.obs_dim} "
                    f"(the model's state_dim)"
                )
        if not (std > 0).all():
            raise BattleError("state std must be > 0 everywhere")
        self.register_buffer("state_mean", torch.as_tensor(mean))
        self.register_buffer("state_std", torch.as_tensor(std))
        self.target_return, self.rtg_scale, self.fixed_std = target_return, rtg_scale, fixed_std
        self.freeze()
        self.reset()

    # -- the live episode ---------------------------------------------------------------

    def reset(self, target_return: float | None = None) -> None:
        if target_return is not None:
            self.target_return = float(target_return)
        past = self.context_length - 1
        self._states: deque[torch.Tensor] = deque(maxlen=past)
        self._actions: deque[torch.Tensor] = deque(maxlen=past)
        self._rtg: deque[float] = deque([self.target_return], maxlen=self.context_length)
        self._t = 0
        self._pending: torch.Tensor | None = None

    def live_state(self) -> Any:
        return (deque(self._states), deque(self._actions), deque(self._rtg), self._t, self._pending)

    def restore_live(self, state: Any) -> None:
        states, actions, rtg, self._t, self._pending = state
        self._states = deque(states, maxlen=self.context_length - 1)
        self._actions = deque(actions, maxlen=self.context_length - 1)
        self._rtg = deque(rtg, maxlen=self.context_length)

    def _remember(self, obs: torch.Tensor) -> None:
        self._pending = obs.detach().to("cpu", torch.float32).clone()

    def record(self, action: np.ndarray, reward: float, state: np.ndarray | None = None) -> None:
        seen = self._pending
        if seen is None:
            if state is None:
                raise BattleError("record: the victim was not asked for an action this step")
            seen = torch.as_tensor(np.asarray(state, dtype=np.float32).reshape(-1))
        if self.context_length > 1:
            self._states.append(seen)
            self._actions.append(torch.as_tensor(np.asarray(action, np.float32).reshape(-1)))
        self._rtg.append(self._rtg[-1] - float(reward))
        self._t += 1
        self._pending = None

    def snapshot(self, rows: int = 1) -> Context:
        k, n = self.context_length, len(self._states)
        states = torch.zeros(k - 1, self.obs_dim)
        actions = torch.zeros(k - 1, self.act_dim)
        if n:
            states[k - 1 - n :] = torch.stack(list(self._states))
            actions[k - 1 - n :] = torch.stack(list(self._actions))
        rtg = torch.zeros(k)
        rtg[k - 1 - n :] = torch.as_tensor(list(self._rtg)[-(n + 1) :])
        steps = torch.zeros(k, dtype=torch.long)
        steps[k - 1 - n :] = torch.arange(self._t - n, self._t + 1)
        mask = torch.zeros(k)
        mask[k - 1 - n :] = 1.0
        ctx = Context(states, actions, rtg, steps, mask)
        return Context(*(x.unsqueeze(0).repeat(rows, *([1] * x.dim())) for x in ctx))

    # -- the model ----------------------------------------------------------------------

    def predict(self, obs: torch.Tensor, context: Context) -> torch.Tensor:
        if context.rows() != obs.shape[0]:
            raise BattleError(f"{obs.shape[0]} states but {context.rows()} contexts")
        states = torch.cat([context.states, obs.unsqueeze(1)], dim=1)
        mask = context.mask
        states = (states - self.state_mean) / self.state_std * mask.unsqueeze(-1)
        current = obs.new_zeros(obs.shape[0], 1, self.act_dim)  # not yet taken (never read)
        actions = torch.cat([context.actions, current], dim=1)
        # the outer loss differentiates twice (torch.func): only SDPA's math kernel can
        kernel = sdpa_kernel(SDPBackend.MATH) if torch.is_grad_enabled() else nullcontext()
        with kernel:
            if torch.is_grad_enabled() and not any(x.requires_grad for x in context):
                return self._predict_split(states, actions, context)
            out = self._model(states, actions, context)
        return out.action_preds[:, -1]

    def _predict_split(
        self, states: torch.Tensor, actions: torch.Tensor, context: Context
    ) -> torch.Tensor:
        """The current state's action, the stored past run without gradients.

        Attention is causal, so the tokens before the current state's (the past steps and
        the current return-to-go) do not depend on it: their keys and values are computed
        once under ``no_grad`` and only the current state's token runs with gradients: half
        the time of differentiating the whole window (``benchmarks/dt/cost.json``). Same
        numbers as the full forward (tests/test_dt.py)."""
        m, rows, steps = self.model, states.shape[0], states.shape[1]
        time = m.embed_timestep(context.timesteps.clamp(max=self.max_ep_len - 1))
        rtg = (context.returns_to_go / self.rtg_scale).unsqueeze(-1)
        tokens = torch.stack(
            (
                m.embed_return(rtg) + time,
                m.embed_state(states) + time,
                m.embed_action(actions) + time,
            ),
            dim=2,
        ).reshape(rows, 3 * steps, -1)
        mask = context.mask.repeat_interleave(3, dim=1)
        zeros = torch.zeros_like(mask, dtype=torch.long)
        with torch.no_grad():  # the past: R_1, s_1, a_1, ..., a_{K-1}, R_K
            past = m.encoder(
                inputs_embeds=m.embed_ln(tokens[:, :-2]),
                attention_mask=mask[:, :-2],
                position_ids=zeros[:, :-2],
                use_cache=True,
            )
        name = _cache_kwarg(m.encoder)
        cache = {name: getattr(past, name)}
        current = m.encoder(
            inputs_embeds=m.embed_ln(tokens[:, -2:-1]),  # s_K
            attention_mask=mask[:, :-1],
            position_ids=zeros[:, -2:-1],
            use_cache=True,
            **cache,
        )
        return m.predict_action(current.last_hidden_state[:, -1])

    def _model(self, states: torch.Tensor, actions: torch.Tensor, context: Context) -> Any:
        return self.model(
            states=states,
            actions=actions,
            returns_to_go=(context.returns_to_go / self.rtg_scale).unsqueeze(-1),
            timesteps=context.timesteps.clamp(max=self.max_ep_len - 1),
            attention_mask=context.mask,
            return_dict=True,
        )


# -- folders ----------------------------------------------------------------------------


def save_dt(folder: Path, victim: DTVictim, extra: dict[str, Any] | None = None) -> None:
    """Write ``victim`` as a DT folder (Hugging Face layout plus normalisation)."""
    folder = Path(folder)
    config = victim.model.config.to_dict()
    config["battle"] = {
        "kind": "decision_transformer",
        "context": victim.context_length,
        "rtg_scale": victim.rtg_scale,
        "target_return": victim.target_return,
        "fixed_std": victim.fixed_std,
        **(extra or {}),
    }
    write_json(folder / "config.json", config)
    save_weights(folder / "model.safetensors", victim.model)
    save_arrays(
        folder / NORMALISATION,
        {
            "state_mean": victim.state_mean.cpu().numpy(),
            "state_std": victim.state_std.cpu().numpy(),
        },
    )
    write_meta(folder, None)


def _read_weights(folder: Path) -> dict[str, torch.Tensor]:
    if (folder / "model.safetensors").is_file():
        return load_tensors(folder / "model.safetensors")
    path = folder / "pytorch_model.bin"
    if not path.is_file():
        raise BattleError(f"{folder} has neither model.safetensors nor pytorch_model.bin")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling refused or corrupt file: one line either way
        raise BattleError(f"{path} cannot be read with weights_only=True: {exc}") from None
    if not isinstance(state, dict):
        raise BattleError(f"{path} holds a {type(state).__name__}, not a state dict")
    return state


def load_hf_checkpoint(
    folder: Path,
    state_mean: np.ndarray,
    state_std: np.ndarray,
    target_return: float,
    context: int = 20,
    rtg_scale: float = 1000.0,
    env_dims: tuple[int, int] | None = None,
    fixed_std: float = 0.1,
    device: torch.device | str = "cpu",
) -> DTVictim:
    """A DT victim from a Hugging Face checkpoint folder (``config.json`` and
    ``model.safetensors`` or ``pytorch_model.bin``), with the state normalisation of its
    training data. ``env_dims``: the env's (obs_dim, act_dim), checked against the model's."""
    tf = require_transformers()
    folder = Path(folder)
    check_context(context)
    raw = dict(read_json(folder / "config.json"))
    raw.pop("battle", None)
    if raw.get("model_type") != "decision_transformer":
        raise BattleError(f"{folder}/config.json is not a decision_transformer config")
    try:
        hf = tf.DecisionTransformerConfig.from_dict(raw)
    except (TypeError, ValueError) as exc:
        raise BattleError(f"{folder}/config.json is invalid: {exc}") from None
    dims = (int(hf.state_dim), int(hf.act_dim))
    if env_dims is not None and tuple(env_dims) != dims:
        raise BattleError(
            f"{folder}: the model takes {dims[0]} states and gives {dims[1]} actions, "
            f"but the env has {env_dims[0]} and {env_dims[1]}"
        )
    model = tf.DecisionTransformerModel(hf)
    state = {k: v for k, v in _read_weights(folder).items() if not k.endswith(OLD_GPT2_BUFFERS)}
    own = model.state_dict()
    missing, unexpected = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    if missing or unexpected:
        raise BattleError(
            f"{folder}: weights do not fit the config (missing {missing}, unexpected {unexpected})"
        )
    for key, value in state.items():
        if value.shape != own[key].shape:
            raise BattleError(
                f"{folder}: {key} has shape {tuple(value.shape)}, expected {tuple(own[key].shape)}"
            )
    model.load_state_dict(state)
    model.eval()
    victim = DTVictim(model, state_mean, state_std, context, target_return, rtg_scale, fixed_std)
    return victim.to(device)


def load_dt(folder: Path, device: torch.device | str = "cpu", **overrides: Any) -> DTVictim:
    """Load a DT folder written by :func:`save_dt`; ``overrides`` (``context``,
    ``target_return``, ``rtg_scale``, ``fixed_std``, ``env_dims``) replace stored settings."""
    folder = Path(folder)
    section = dict(read_json(folder / "config.json")).get("battle")
    if not isinstance(section, dict):
        raise BattleError(
            f"{folder}/config.json has no 'battle' section: load a public checkpoint with "
            "load_hf_checkpoint and its state mean/std"
        )
    norm = load_tensors(folder / NORMALISATION)
    if set(norm) != {"state_mean", "state_std"}:
        raise BattleError(f"{folder / NORMALISATION} must hold state_mean and state_std")
    keys = ("context", "rtg_scale", "target_return", "fixed_std")
    settings: dict[str, Any] = {k: section[k] for k in keys if k in section}
    settings.update(overrides)
    if "target_return" not in settings:
        raise BattleError(f"{folder}: no target_return stored or given")
    return load_hf_checkpoint(
        folder, norm["state_mean"].numpy(), norm["state_std"].numpy(), device=device, **settings
    )
