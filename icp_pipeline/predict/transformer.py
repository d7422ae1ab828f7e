"""The learned interaction-aware predictor (SPEC §2 ``transformer``).

Each agent works in its own frame (x along its constant-velocity heading). Per agent, an MLP
encodes the observed motion relative to its last valid position (the 5 relative positions, their
validity, its speed), its position relative to the arena centre (circle-crossing goals lie near
the 6 m circle about the origin, so this tells when a human will slow down at its goal) and a
robot flag. Attention across the agents of a scene (robot included as agent 0; agents with no
valid frame masked out as keys) takes its weights from an MLP of rotation-invariant pair
geometry at t (distance, relative and closing speeds, closest approach at constant velocities:
what ORCA reacts to), H heads, computed with matmuls over the agent axis. Each head returns the
attention-weighted relative position, relative velocity, closest-approach offset and its
direction of the others, in the query's frame, and mixes the others' encodings with the same
weights in a residual layer. A decoder predicts each human's T_pred displacements as offsets
from its constant-velocity extrapolation (``cv.extrapolation``), rotated back to the world
frame. The model is equivariant to rotations about the origin and computes in float32; the
predictor interface is float64 numpy. One batched call serves every window of an ICP iteration.

Shapes: ``B`` scenes, ``A`` = 1+N agents, ``N`` humans, ``T_obs``, ``T_pred``, ``D`` width,
``E`` pair hidden width, ``H`` heads per layer, ``L`` layers, ``F`` pair features.
"""

from __future__ import annotations

import ctypes
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from numba import njit
from torch import nn

from icp_pipeline.predict.base import T_OBS, T_PRED, TIME_STEP, check_input
from icp_pipeline.predict.inference import SEEN as _SEEN
from icp_pipeline.predict.inference import Inference

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "transformer.pt"
CHECKPOINT_FORMAT = "icp_pipeline.predict.transformer/1"
_AGENT_IN = 3 * T_OBS + 5  # relative positions, validity, velocity, arena position, robot flag
ARENA_RADIUS = 6.0  # m, circle-crossing starts and goals lie near this circle about the origin
_PAIR_IN = 9  # see pair_features
_HORIZON = 5.0  # s, ORCA's time horizon, for the closest-approach feature
_LENGTH = 4.0  # m (and s): the unit of positions and times inside the model
_LOGIT_BOUND = 30.0
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters


@dataclass(frozen=True)
class ModelConfig:
    """Hyper-parameters of ``InteractionTransformer``."""

    width: int = 64
    edge_width: int = 16
    heads: int = 8
    layers: int = 1
    ffn_width: int = 64
    decoder_width: int = 64

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if int(value) != value or value < 1:
                raise ValueError(f"{name}: must be a positive integer, got {value}")
        if self.width % self.heads:
            raise ValueError(f"width: must be divisible by heads ({self.heads}), got {self.width}")


class ModelArrays(NamedTuple):
    """Model input as numpy arrays, float32 unless said otherwise.

    motion (B, A, 3·T_obs+5): in the agent's own frame (x along its constant-velocity heading),
    positions relative to the anchor (0 where invalid), validity, the constant-velocity
    estimate (speed, 0) in m/s and the anchor relative to the arena centre / ARENA_RADIUS; then a
    robot flag. current (B, A, 2) constant-velocity position at t relative to the robot's, in
    units of 4 m (zeros for absent agents); velocity (B, A, 2) m/s; heading (B, A, 2) unit
    heading of each agent's frame (a world 2-vector times the conjugate of the heading, as
    complex numbers, is in the agent's frame); present (B, A) bool agents with a valid frame.
    """

    motion: np.ndarray
    current: np.ndarray
    velocity: np.ndarray
    heading: np.ndarray
    present: np.ndarray


class ModelInput(NamedTuple):
    """``ModelArrays`` as torch tensors for ``InteractionTransformer.forward`` (training and the
    float64 reference), heading (B, A) complex64."""

    motion: torch.Tensor
    current: torch.Tensor
    velocity: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor


def model_input(history: np.ndarray, valid: np.ndarray) -> tuple[ModelInput, np.ndarray]:
    """``model_arrays`` as torch tensors (``ModelInput``) and the constant-velocity prediction."""
    arrays, cv = model_arrays(history, valid)
    motion, current, velocity, heading, present = (torch.from_numpy(a) for a in arrays)
    heading = torch.view_as_complex(heading)
    return ModelInput(motion, current, velocity, heading, present), cv


def model_arrays(history: np.ndarray, valid: np.ndarray) -> tuple[ModelArrays, np.ndarray]:
    """Model input and the constant-velocity prediction of validated predictor input.

    history (B, A, T_obs, 2) float64, valid (B, A, T_obs) bool (as from ``check_input``).
    Returns the ``ModelArrays`` and the humans' constant-velocity positions (B, N, T_pred, 2)
    float64, to which the model's offsets are added. An agent that does not move has the world
    frame as its own. Built by one compiled pass (``_model_input_kernel``).
    """
    arrays, cv, finite = _model_arrays(history, valid)
    if not finite:
        raise ValueError("history: every valid entry must be finite")
    return arrays, cv


def _model_arrays(history: np.ndarray, valid: np.ndarray) -> tuple[ModelArrays, np.ndarray, bool]:
    """``model_arrays`` of shape-checked input, and whether every valid entry is finite."""
    hist = np.ascontiguousarray(history, dtype=np.float64)
    mask = np.ascontiguousarray(valid, dtype=np.bool_)
    bsz, n_agents = mask.shape[:2]
    arrays = ModelArrays(
        motion=np.empty((bsz, n_agents, _AGENT_IN), dtype=np.float32),
        current=np.empty((bsz, n_agents, 2), dtype=np.float32),
        velocity=np.empty((bsz, n_agents, 2), dtype=np.float32),
        heading=np.empty((bsz, n_agents, 2), dtype=np.float32),
        present=np.empty((bsz, n_agents), dtype=np.bool_),
    )
    cv = np.empty((bsz, max(n_agents - 1, 0), T_PRED, 2))
    finite = _model_input_kernel(hist, mask, *arrays, cv)
    return arrays, cv, finite


@njit(cache=True)
def _model_input_kernel(history, valid, motion, current, velocity, heading, present, cv):
    """The model input of every agent of every scene in one loop, in float64 (cast to float32
    at the end): the constant-velocity extrapolation (``cv.extrapolation``: anchor at the last
    valid frame, velocity from the last two), the heading v / |v| (the x axis when |v| <= 1e-6
    m/s), the offsets and the anchor rotated into the agent's frame. heading (B, A, 2) float32.
    Returns whether every valid entry of history is finite (the outputs are meaningless
    otherwise)."""
    bsz, n_agents, t_obs = valid.shape
    now = np.empty((n_agents, 2))
    finite = True
    for b in range(bsz):
        for a in range(n_agents):
            for k in range(t_obs):
                if valid[b, a, k] and not (
                    np.isfinite(history[b, a, k, 0]) and np.isfinite(history[b, a, k, 1])
                ):
                    finite = False
            last1 = -1
            last2 = -1
            count = 0
            for k in range(t_obs):
                if valid[b, a, k]:
                    count += 1
                    last2 = last1
                    last1 = k
            if last1 >= 0:
                ax, ay = history[b, a, last1, 0], history[b, a, last1, 1]
            else:
                ax, ay = history[b, a, t_obs - 1, 0], history[b, a, t_obs - 1, 1]
                if not np.isfinite(ax):
                    ax = 0.0
                if not np.isfinite(ay):
                    ay = 0.0
            if last2 >= 0:
                gap = (last1 - last2) * TIME_STEP
                vx = (ax - history[b, a, last2, 0]) / gap
                vy = (ay - history[b, a, last2, 1]) / gap
            else:
                vx, vy = 0.0, 0.0
            age = t_obs - 1 - last1 if last1 >= 0 else 0
            speed = math.sqrt(vx * vx + vy * vy)
            if speed > 1e-6:
                hx, hy = vx / speed, vy / speed
            else:
                hx, hy = 1.0, 0.0
            # relative positions in the agent's frame: (offset) * conj(heading)
            for k in range(t_obs):
                if valid[b, a, k]:
                    ox, oy = history[b, a, k, 0] - ax, history[b, a, k, 1] - ay
                else:
                    ox, oy = 0.0, 0.0
                motion[b, a, 2 * k] = ox * hx + oy * hy
                motion[b, a, 2 * k + 1] = oy * hx - ox * hy
                motion[b, a, 2 * t_obs + k] = 1.0 if valid[b, a, k] else 0.0
            motion[b, a, 3 * t_obs] = speed
            motion[b, a, 3 * t_obs + 1] = 0.0
            motion[b, a, 3 * t_obs + 2] = (ax * hx + ay * hy) / ARENA_RADIUS
            motion[b, a, 3 * t_obs + 3] = (ay * hx - ax * hy) / ARENA_RADIUS
            motion[b, a, 3 * t_obs + 4] = 1.0 if a == 0 else 0.0
            present[b, a] = count > 0
            dt_age = age * TIME_STEP
            now[a, 0] = ax + dt_age * vx
            now[a, 1] = ay + dt_age * vy
            velocity[b, a, 0], velocity[b, a, 1] = vx, vy
            heading[b, a, 0], heading[b, a, 1] = hx, hy
            if a > 0:
                for j in range(cv.shape[2]):
                    step = (age + j + 1) * TIME_STEP
                    cv[b, a - 1, j, 0] = ax + step * vx
                    cv[b, a - 1, j, 1] = ay + step * vy
        for a in range(n_agents):
            if present[b, a]:
                current[b, a, 0] = (now[a, 0] - now[0, 0]) / _LENGTH
                current[b, a, 1] = (now[a, 1] - now[0, 1]) / _LENGTH
            else:
                current[b, a, 0], current[b, a, 1] = 0.0, 0.0
    return finite


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def pair_features(
    current: torch.Tensor, velocity: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rotation-invariant geometry of every (query i, key j) pair at t.

    current (B, A, 2) positions in units of ``_LENGTH`` m, velocity (B, A, 2) m/s; agent 0 the
    robot. Times are in units of ``_LENGTH`` s. Returns features (F = 9, B, A, A): distance,
    relative speed, then scaled by 1 / (distance + 0.1) the closing rate, the speed of i toward j
    and of j toward i; time and distance of the closest approach within ``_HORIZON`` s at
    constant velocities (what ORCA reacts to), whether j is the robot, a constant 1 (the bias of
    the next layer); and the closest-approach time and distance themselves (B, A, A). Inner
    products come from one Gram matrix.
    """
    n_agents = current.shape[1]
    both = torch.cat([current, velocity], dim=1)  # (B, 2A, 2)
    gram = both @ both.transpose(1, 2)  # (B, 2A, 2A)
    pp, pv = gram[:, :n_agents, :n_agents], gram[:, :n_agents, n_agents:]  # p_i·p_j, p_i·v_j
    vv, vp = gram[:, n_agents:, n_agents:], gram[:, n_agents:, :n_agents]  # v_i·v_j, v_i·p_j
    p2, v2 = pp.diagonal(dim1=1, dim2=2), vv.diagonal(dim1=1, dim2=2)
    pv_self = pv.diagonal(dim1=1, dim2=2)
    dist2 = (p2[:, :, None] + p2[:, None, :] - 2.0 * pp).clamp_min_(0.0)
    speed2 = (v2[:, :, None] + v2[:, None, :] - 2.0 * vv).clamp_min_(0.0)
    toward_i = vp - pv_self[:, :, None]  # (p_j - p_i)·v_i
    toward_j = pv_self[:, None, :] - pv  # (p_j - p_i)·v_j
    dp_dv = toward_j - toward_i
    t_min = (dp_dv / (speed2 + 1e-3)).neg_().clamp_(0.0, _HORIZON / _LENGTH)
    d_min = (dist2 + t_min * (2.0 * dp_dv + t_min * speed2)).clamp_min_(0.0).sqrt_()
    dist = dist2.sqrt_()
    robot = torch.zeros_like(dist)
    robot[:, :, 0] = 1.0
    ones = torch.ones_like(dist)
    feats = torch.stack(
        [dist, speed2.sqrt_(), dp_dv, toward_i, toward_j, t_min, d_min, robot, ones]
    )
    feats[2:5] *= (dist + 0.1).reciprocal_()
    return feats, t_min, d_min


class InteractionLayer(nn.Module):
    """Attention across agents with given weights, then an MLP of the agent and what it gathered
    (residual)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        d = config.width
        self.heads = config.heads
        self.value = nn.Linear(d, d)
        self.ffn = _mlp([2 * d, config.ffn_width, d])

    def forward(self, x: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """x (B, A, D); weights (B, H, A, A) attention of query i on key j (rows sum to 1)
        -> (B, A, D)."""
        bsz, n_agents, d = x.shape
        v = self.value(x).view(bsz, n_agents, self.heads, -1).transpose(1, 2)
        mixed = (weights @ v).transpose(1, 2).reshape(bsz, n_agents, d)
        return x + self.ffn(torch.cat([x, mixed], dim=-1))


class InteractionTransformer(nn.Module):
    """Offsets (B, N, T_pred, 2) from the humans' constant-velocity extrapolation.

    Attention weights of every layer and head come from an MLP of the pair geometry
    (``pair_features``), softmax over the unmasked keys (an agent always sees itself); a first
    aggregation returns each head's attention-weighted pair vectors (``_SEEN``), added to the
    agent encoding, so that the layers know where the attended agents are and whether they are
    on a collision course.
    """

    def __init__(self, config: ModelConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        d, k = config.width, config.heads * config.layers
        self.encoder = _mlp([_AGENT_IN, d, d])
        self.pair_hidden = nn.Linear(_PAIR_IN, config.edge_width, bias=False)  # F has a ones row
        self.pair_logits = nn.Linear(config.edge_width, k, bias=False)  # softmax ignores a bias
        self.geometry = nn.Linear(_SEEN * k, d)
        self.layers = nn.ModuleList(InteractionLayer(config) for _ in range(config.layers))
        self.norm = nn.LayerNorm(d)
        self.decoder = _mlp([d, config.decoder_width, 2 * T_PRED])
        self._initialise(generator)

    def _initialise(self, generator: torch.Generator | None) -> None:
        """Uniform(±1/√fan_in) weights and biases from ``generator``; the last decoder layer is
        zero so that an untrained model predicts constant velocity."""
        with torch.no_grad():
            for module in self.modules():
                if isinstance(module, nn.Linear):
                    bound = 1.0 / math.sqrt(module.in_features)
                    module.weight.uniform_(-bound, bound, generator=generator)
                    if module.bias is not None:
                        module.bias.uniform_(-bound, bound, generator=generator)
            self.decoder[-1].weight.zero_()
            self.decoder[-1].bias.zero_()

    def attention(
        self, current: torch.Tensor, velocity: torch.Tensor, present: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Attention weights (H·L, B, A, A) of query i on key j, masked keys (absent agents other
        than i itself) exactly 0, and the time and distance of closest approach (B, A, A).
        current, velocity (B, A, 2) as in ``pair_features``; present (B, A) bool."""
        bsz, n_agents = present.shape
        feats, t_min, d_min = pair_features(current, velocity)
        hidden = (self.pair_hidden.weight @ feats.view(_PAIR_IN, -1)).relu_()  # (E, B·A·A)
        logits = self.pair_logits.weight @ hidden
        logits = logits.view(-1, bsz, n_agents, n_agents)  # (H·L, B, A, A)
        eye = torch.eye(n_agents, dtype=torch.bool, device=present.device)
        # bounded logits need no max subtraction; masked keys get exp(-inf) = 0
        logits.clamp_(-_LOGIT_BOUND, _LOGIT_BOUND)
        logits.masked_fill_(~present[:, None, :] & ~eye, -math.inf)
        weights = logits.exp_()
        return weights / weights.sum(dim=-1, keepdim=True), t_min, d_min

    def forward(self, inputs: ModelInput) -> torch.Tensor:
        """``ModelInput`` of B scenes, A = 1+N agents -> world-frame offsets (B, N, T_pred, 2)."""
        motion, current, velocity, heading, present = inputs
        bsz, n_agents = present.shape
        h = self.config.heads
        weights, t_min, d_min = self.attention(current, velocity, present)
        state = torch.cat([current, velocity], dim=-1)
        rel = state[:, None, :, :] - state[:, :, None, :]  # (B, A, A, 4): key j minus query i
        closest = rel[..., :2] + rel[..., 2:] * t_min[..., None]
        unit = closest / (d_min[..., None] + 0.1)
        pairs = torch.cat([rel, closest, unit], dim=-1)  # (B, A, A, _SEEN)
        seen = weights.permute(1, 2, 0, 3) @ pairs  # (B, A, H·L, _SEEN), world frame
        seen = torch.view_as_complex(seen.view(bsz, n_agents, -1, 2)) * heading.conj()[..., None]
        seen = torch.view_as_real(seen).view(bsz, n_agents, -1)  # 2-vectors in the query's frame
        x = self.encoder(motion) + self.geometry(seen)
        weights = weights.transpose(0, 1)  # (B, H·L, A, A)
        for k, layer in enumerate(self.layers):
            x = layer(x, weights[:, k * h : (k + 1) * h])
        return self._decode(x, heading)

    def _decode(self, x: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Agent encodings (B, A, D) -> world-frame offsets (B, N, T_pred, 2)."""
        bsz, n_agents = heading.shape
        out = self.decoder(self.norm(x)).view(bsz, n_agents, T_PRED, 2)[:, 1:]
        return torch.view_as_real(torch.view_as_complex(out) * heading[:, 1:, None])  # world


def retain_freed_memory() -> None:
    """Keep freed heap memory for reuse rather than returning it to the OS (glibc; process-wide).

    Measured on this project's 2-core VMs: glibc gives the heap back after almost every 112-scene
    call, and touching the ~1-2.5 MB of fresh pages again costs 0.5-1.5 ms (page faults) per
    call. Raising M_MMAP_THRESHOLD to 32 MB and M_TRIM_THRESHOLD to 256 MB removes them; the
    process keeps up to that much freed memory. Does nothing where ``mallopt`` is unavailable.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(_M_MMAP_THRESHOLD, 32 << 20)
    mallopt(_M_TRIM_THRESHOLD, 256 << 20)


class TransformerPredictor:
    """``Predictor`` around a trained ``InteractionTransformer``: inference in float32 through
    ``predict.inference`` (numba, the same bits on every CPU; torch only holds the weights).
    ``retain_memory`` calls ``retain_freed_memory`` (process-wide allocator setting, see
    there)."""

    def __init__(self, model: InteractionTransformer, retain_memory: bool = True) -> None:
        self.model = model.eval()
        self.inference = Inference(self.model, _HORIZON / _LENGTH, _LOGIT_BOUND)
        if retain_memory:
            retain_freed_memory()

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str | Path | None = None,
        *,
        time_step: float = TIME_STEP,
        t_obs: int = T_OBS,
        t_pred: int = T_PRED,
        scenario: str = "icp_pipeline.sim.CircleCrossing",
    ) -> TransformerPredictor:
        """Load ``checkpoint`` (default: the one shipped in the package). The settings it will
        be used with (time step, T_obs, T_pred, the scenario generator's target) must match its
        card, the ``card`` entry of the ``transformer.json`` beside it (ValueError naming the
        setting otherwise)."""
        path = Path(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint)
        check_card(
            read_card(path), time_step=time_step, t_obs=t_obs, t_pred=t_pred, scenario=scenario
        )
        return cls(load_checkpoint(path))

    def predict(self, history: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """history (B, 1+N, T_obs, 2), valid (B, 1+N, T_obs) bool -> (B, N, T_pred, 2) float64."""
        if (
            type(history) is np.ndarray
            and type(valid) is np.ndarray
            and history.dtype == np.float64
            and valid.dtype == np.bool_
            and history.ndim == 4
            and history.shape[1] >= 1
            and history.shape[2:] == (T_OBS, 2)
            and valid.shape == history.shape[:3]
        ):  # check_input's checks, the finiteness one inside the compiled pass
            arrays, cv, finite = _model_arrays(history, valid)
            if not finite:
                check_input(history, valid)  # raises its ValueError
        else:
            arrays, cv = model_arrays(*check_input(history, valid))
        if cv.shape[1] == 0:
            return cv
        return self.inference.predict(arrays, cv)


def read_card(checkpoint: Path) -> dict:
    """The ``card`` of the training card ``transformer.json`` beside ``checkpoint`` ({} when
    there is none: nothing to check against)."""
    beside = checkpoint.with_suffix(".json")
    if not beside.is_file():
        return {}
    try:
        return json.loads(beside.read_text()).get("card", {})
    except (json.JSONDecodeError, AttributeError) as err:
        raise ValueError(f"checkpoint: its card {beside} is not readable JSON ({err})") from err


def training_card(scenario: str = "icp_pipeline.sim.CircleCrossing") -> dict:
    """What a checkpoint trained by this package was trained for (the ``card`` entry)."""
    return {"time_step": TIME_STEP, "t_obs": T_OBS, "t_pred": T_PRED, "scenario": scenario}


def check_card(card: dict, **settings: object) -> None:
    """ValueError naming the first setting that differs from the checkpoint's card."""
    for key, value in settings.items():
        if key in card and card[key] != value:
            raise ValueError(
                f"{key}: the configuration says {value!r}, the checkpoint was trained with "
                f"{card[key]!r}"
            )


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
