"""The learned interaction-aware predictor (SPEC §2 ``transformer``).

Per agent, an MLP encodes the observed motion relative to the agent's last valid position (the
5 relative positions, their validity and the constant-velocity estimate); attention layers across
the agents of a scene (robot included, as agent 0 with a learned type embedding) mix the
encodings, with attention biases from relative-geometry features of each pair (relative position
and velocity at t, distance, closing speed, closest approach) and values that carry the others'
relative positions and velocities; agents with no valid frame are masked out as keys. A decoder predicts each human's T_pred displacements as offsets from its
constant-velocity extrapolation (``cv.extrapolation``). The model is translation invariant and
computes in float32; the predictor interface is float64 numpy.

Shapes: ``B`` scenes, ``A`` = 1+N agents, ``N`` humans, ``T_obs``, ``T_pred``, ``D`` width,
``E`` edge width, ``H`` heads.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from icp_pipeline.predict.base import T_OBS, T_PRED, TIME_STEP, check_input
from icp_pipeline.predict.cv import extrapolation

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "transformer.pt"
CHECKPOINT_FORMAT = "icp_pipeline.predict.transformer/1"
_AGENT_IN = 3 * T_OBS + 2  # relative positions, validity, velocity
_PAIR_IN = 8  # see pair_features
_HORIZON = 5.0  # s, ORCA's time horizon, for the closest-approach feature


@dataclass(frozen=True)
class ModelConfig:
    """Hyper-parameters of ``InteractionTransformer``."""

    width: int = 64
    edge_width: int = 16
    heads: int = 4
    layers: int = 2
    ffn_width: int = 96
    decoder_width: int = 64

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if int(value) != value or value < 1:
                raise ValueError(f"{name}: must be a positive integer, got {value}")
        if self.width % self.heads:
            raise ValueError(f"width: must be divisible by heads ({self.heads}), got {self.width}")


class ModelInput(NamedTuple):
    """Model input, float32 unless said otherwise.

    motion (B, A, 3·T_obs+2): positions relative to the anchor (0 where invalid), validity, and
    the constant-velocity estimate in m/s; current (B, A, 2) constant-velocity position at t
    relative to the robot's; velocity (B, A, 2) m/s; present (B, A) bool agents with a valid frame.
    """

    motion: torch.Tensor
    current: torch.Tensor
    velocity: torch.Tensor
    present: torch.Tensor


def model_input(history: np.ndarray, valid: np.ndarray) -> tuple[ModelInput, np.ndarray]:
    """Model input and the constant-velocity prediction of validated predictor input.

    history (B, A, T_obs, 2) float64, valid (B, A, T_obs) bool (as from ``check_input``).
    Returns the ``ModelInput`` and the humans' constant-velocity positions (B, N, T_pred, 2)
    float64, to which the model's offsets are added.
    """
    ex = extrapolation(history, valid)
    rel = np.where(valid[..., None], history - ex.anchor[..., None, :], 0.0)
    bsz, n_agents = valid.shape[:2]
    motion = np.concatenate(
        [rel.reshape(bsz, n_agents, 2 * T_OBS), valid, ex.velocity], axis=-1, dtype=np.float32
    )
    now = ex.anchor + (ex.age * TIME_STEP)[..., None] * ex.velocity
    inputs = ModelInput(
        motion=torch.from_numpy(motion),
        current=torch.from_numpy((now - now[:, :1]).astype(np.float32)),
        velocity=torch.from_numpy(ex.velocity.astype(np.float32)),
        present=torch.from_numpy(ex.n_valid > 0),
    )
    return inputs, ex.positions()[:, 1:]


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def pair_features(current: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
    """Relative geometry of every (query i, key j) pair at t.

    current, velocity: (B, A, 2). Returns (B, A, A, 8): p_j - p_i (2), v_j - v_i (2), distance,
    closing speed, speed of i toward j, and the distance at the closest approach within
    ``_HORIZON`` s if both kept their velocities (the quantity ORCA reacts to).
    """
    dp = current[:, None, :, :] - current[:, :, None, :]
    dv = velocity[:, None, :, :] - velocity[:, :, None, :]
    dist = torch.linalg.vector_norm(dp, dim=-1, keepdim=True)
    inv = 1.0 / (dist + 0.1)
    dp_dv = (dp * dv).sum(-1, keepdim=True)
    toward = (dp * velocity[:, :, None, :]).sum(-1, keepdim=True) * inv
    t_min = (-dp_dv / ((dv * dv).sum(-1, keepdim=True) + 1e-3)).clamp(0.0, _HORIZON)
    d_min = torch.linalg.vector_norm(dp + dv * t_min, dim=-1, keepdim=True)
    return torch.cat([dp * 0.25, dv, dist * 0.25, -dp_dv * inv, toward, d_min], dim=-1)


class InteractionLayer(nn.Module):
    """Pre-norm attention across agents, then an MLP.

    Attention logits get a per-head bias from the pair geometry; each head's value carries, beside
    the learned vector, the key's position and velocity, so that the head returns the
    attention-weighted relative position and velocity of the others.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        d, h = config.width, config.heads
        self.heads = h
        self.norm1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d + 4 * h, d)
        self.norm2 = nn.LayerNorm(d)
        self.ffn = _mlp([d, config.ffn_width, d])

    def forward(self, x: torch.Tensor, bias: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """x (B, A, D); bias (B, H, A, A) logit bias, -inf for masked keys; state (B, 1, A, 4)
        scaled position and velocity -> (B, A, D)."""
        bsz, n_agents, d = x.shape
        h = self.heads
        q, k, v = self.qkv(self.norm1(x)).view(bsz, n_agents, 3, h, d // h).permute(2, 0, 3, 1, 4)
        logits = torch.baddbmm(
            bias.reshape(-1, n_agents, n_agents),
            q.reshape(-1, n_agents, d // h),
            k.reshape(-1, n_agents, d // h).transpose(1, 2),
            alpha=1.0 / math.sqrt(d // h),
        ).view(bsz, h, n_agents, n_agents)
        weights = torch.exp(logits - logits.amax(dim=-1, keepdim=True))
        values = torch.cat([v, state.expand(bsz, h, n_agents, 4)], dim=-1)
        mixed = (weights @ values) / weights.sum(dim=-1, keepdim=True)  # (B, H, A, D/H + 4)
        mixed = torch.cat([mixed[..., : d // h], mixed[..., d // h :] - state], dim=-1)
        x = x + self.out(mixed.transpose(1, 2).reshape(bsz, n_agents, d + 4 * h))
        return x + self.ffn(self.norm2(x))


class InteractionTransformer(nn.Module):
    """Offsets (B, N, T_pred, 2) from the humans' constant-velocity extrapolation."""

    def __init__(self, config: ModelConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        d = config.width
        self.encoder = _mlp([_AGENT_IN, d, d])
        self.robot_embedding = nn.Parameter(torch.zeros(d))
        self.pair_bias = _mlp([_PAIR_IN, config.edge_width, config.heads * config.layers])
        self.layers = nn.ModuleList(InteractionLayer(config) for _ in range(config.layers))
        self.norm = nn.LayerNorm(d)
        self.decoder = _mlp([2 * d, config.decoder_width, 2 * T_PRED])
        self._initialise(generator)

    def _initialise(self, generator: torch.Generator | None) -> None:
        """Uniform(±1/√fan_in) weights and biases from ``generator``; the last decoder layer is
        zero so that an untrained model predicts constant velocity."""
        with torch.no_grad():
            for module in self.modules():
                if isinstance(module, nn.Linear):
                    bound = 1.0 / math.sqrt(module.in_features)
                    module.weight.uniform_(-bound, bound, generator=generator)
                    module.bias.uniform_(-bound, bound, generator=generator)
            self.decoder[-1].weight.zero_()
            self.decoder[-1].bias.zero_()

    def forward(self, inputs: ModelInput) -> torch.Tensor:
        """``ModelInput`` of B scenes with A = 1+N agents -> offsets (B, N, T_pred, 2)."""
        motion, current, velocity, present = inputs
        bsz, n_agents = present.shape
        h = self.config.heads
        x0 = self.encoder(motion)
        x0 = torch.cat([x0[:, :1] + self.robot_embedding, x0[:, 1:]], dim=1)
        eye = torch.eye(n_agents, dtype=torch.bool, device=present.device)
        blocked = ~present[:, None, :] & ~eye  # (B, A, A): key j hidden from query i
        bias = self.pair_bias(pair_features(current, velocity)).masked_fill(
            blocked[..., None], -math.inf
        )  # (B, A, A, H·L)
        bias = bias.permute(0, 3, 1, 2)
        state = torch.cat([current * 0.25, velocity], dim=-1)[:, None]  # (B, 1, A, 4)
        x = x0
        for k, layer in enumerate(self.layers):
            x = layer(x, bias[:, k * h : (k + 1) * h], state)
        out = self.decoder(torch.cat([self.norm(x[:, 1:]), x0[:, 1:]], dim=-1))
        return out.view(bsz, n_agents - 1, T_PRED, 2)


class TransformerPredictor:
    """``Predictor`` around a trained ``InteractionTransformer`` (inference in float32, one batched
    call under ``torch.inference_mode``). Thread count is the caller's choice
    (``torch.set_num_threads(1)`` is steadier on a shared machine)."""

    def __init__(self, model: InteractionTransformer) -> None:
        self.model = model.eval()

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> TransformerPredictor:
        """Load ``path`` (default: the checkpoint shipped in the package)."""
        return cls(load_checkpoint(DEFAULT_CHECKPOINT if path is None else path))

    def predict(self, history: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """history (B, 1+N, T_obs, 2), valid (B, 1+N, T_obs) bool -> (B, N, T_pred, 2) float64."""
        hist, mask = check_input(history, valid)
        inputs, cv = model_input(hist, mask)
        if cv.shape[1] == 0:
            return cv
        with torch.inference_mode():
            offsets = self.model(inputs)
        return cv + offsets.numpy().astype(np.float64)


def save_checkpoint(model: InteractionTransformer, path: str | Path) -> None:
    """Write the model's state_dict and hyper-parameters (plain tensors and dicts) to ``path``."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": asdict(model.config),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
    }
    torch.save(payload, Path(path))


def load_checkpoint(path: str | Path) -> InteractionTransformer:
    """The model stored at ``path`` (loaded with ``weights_only=True``), in eval mode.

    Raises FileNotFoundError for a missing file and ValueError naming the file when it is not a
    readable checkpoint of this format.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no such file {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for a damaged file
        raise ValueError(f"checkpoint: {path} is not a readable torch file ({err})") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint: {path} is not a {CHECKPOINT_FORMAT} checkpoint")
    try:
        model = InteractionTransformer(ModelConfig(**payload["config"]))
        model.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        raise ValueError(f"checkpoint: {path} does not hold a valid model ({err})") from err
    return model.eval()
