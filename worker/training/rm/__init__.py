"""The task-agnostic reward model r_HF (docs/reward_model.md): windows, model, loss, trainer, ensemble, export."""

from worker.training.rm.config import ProgressFn, RMTrainConfig
from worker.training.rm.ensemble import (
    EnsembleResult,
    RewardEnsemble,
    disagreement,
    preference_probabilities,
    train_ensemble,
)
from worker.training.rm.export import (
    RMArtifact,
    TrainedArtifact,
    load_reward_model,
    load_torchscript,
    read_card,
    save_reward_model,
    train_and_save,
)
from worker.training.rm.labelers import LABELER_MODELS, LabelerModelName, LabelerNoise
from worker.training.rm.loss import (
    bradley_terry_loss,
    mistake_model_loss,
    preference_probability,
    temperature_model_loss,
)
from worker.training.rm.metrics import evaluate
from worker.training.rm.model import RewardModel, RewardModelConfig, StepRewardBuffer, step_rewards
from worker.training.rm.trainer import RewardModelTrainer, TrainResult, train_reward_model
from worker.training.rm.training_data import prepare_data, validation_mask
from worker.training.rm.windows import (
    WINDOW,
    LabelledPair,
    PreferencePair,
    Trajectory,
    WindowDataset,
    build_window_dataset,
    num_windows,
    pair_windows,
    to_preference,
    to_preferences,
)

__all__ = [
    "LABELER_MODELS",
    "WINDOW",
    "EnsembleResult",
    "LabelerModelName",
    "LabelerNoise",
    "LabelledPair",
    "PreferencePair",
    "ProgressFn",
    "RMArtifact",
    "RMTrainConfig",
    "RewardEnsemble",
    "RewardModel",
    "RewardModelConfig",
    "RewardModelTrainer",
    "StepRewardBuffer",
    "TrainResult",
    "TrainedArtifact",
    "Trajectory",
    "WindowDataset",
    "bradley_terry_loss",
    "build_window_dataset",
    "disagreement",
    "evaluate",
    "load_reward_model",
    "load_torchscript",
    "mistake_model_loss",
    "num_windows",
    "pair_windows",
    "preference_probabilities",
    "preference_probability",
    "prepare_data",
    "read_card",
    "save_reward_model",
    "step_rewards",
    "temperature_model_loss",
    "to_preference",
    "to_preferences",
    "train_and_save",
    "train_ensemble",
    "train_reward_model",
    "validation_mask",
]
