"""Trajectory predictors (SPEC §2): the protocol, constant velocity, the learned transformer."""

from icp_pipeline.predict.base import T_OBS, T_PRED, TIME_STEP, Predictor, check_input
from icp_pipeline.predict.cv import ConstantVelocity, Extrapolation, extrapolation
from icp_pipeline.predict.history import Windows, history_from_frames, windows
from icp_pipeline.predict.transformer import (
    DEFAULT_CHECKPOINT,
    InteractionTransformer,
    ModelConfig,
    TransformerPredictor,
    load_checkpoint,
    save_checkpoint,
)

__all__ = [
    "DEFAULT_CHECKPOINT",
    "T_OBS",
    "T_PRED",
    "TIME_STEP",
    "ConstantVelocity",
    "Extrapolation",
    "InteractionTransformer",
    "ModelConfig",
    "Predictor",
    "TransformerPredictor",
    "Windows",
    "check_input",
    "extrapolation",
    "history_from_frames",
    "load_checkpoint",
    "save_checkpoint",
    "windows",
]
