"""The learners' configs, as plain dataclasses that import no torch: a command checks its config (an unknown key,
a bad value) and refuses it in a moment, before it loads a network. The learners read them from here:
:class:`PPOConfig` (:mod:`.ppo`), :class:`SSLConfig` (:mod:`.ssl`), the trainer's :class:`LearnerConfig` and its
parts (:mod:`.trainer`), imitation's :class:`ImitationConfig` and DAgger's :class:`DaggerConfig`
(:mod:`.imitation`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from typing import Literal

from pipeline.config import ConfigError
from pipeline.threads import AUGMENT_THREADS, AugmentThreads

AUG_MODES = ("episodic", "inconsistent", "none")  # the augmentation's modes (pipeline/algos/augment.py)
PRECISION_NAMES = ("fp32", "bf16")  # the learner's encoder dtypes (pipeline/algos/trainer.py PRECISIONS)


@dataclass
class PPOConfig:
    """PPO hyperparameters; the defaults are Table 3 of the paper."""

    clip_coef: float = 0.2  # PPO clip
    update_epochs: int = 4  # PPO epochs
    num_minibatches: int = 2  # number of batches per epoch
    learning_rate: float = 1.25e-4  # Adam
    adam_eps: float = 1e-5  # epsilon
    gamma: float = 0.99
    gae_lambda: float = 0.95  # Table 3's tau
    vf_coef: float = 0.5  # value loss coefficient
    ent_coef: float = 0.01  # entropy loss coefficient
    max_grad_norm: float = 0.5
    normalize_advantages: bool = False  # Table 3: "normalized False"
    # Value clipping as in habitat and CleanRL, by clip_coef, around the values of the update's first forward pass
    # (not the stored policy.value); the scalar head only, HL-Gauss is never clipped. See value_loss.
    clip_value_loss: bool = True
    target_kl: float | None = None  # early stop of the epoch loop; None (off) as in the paper
    # Fine-tuning a cloned policy (TrainConfig.init_from): a smaller rate for everything but the value head, so
    # early, noisy advantages do not undo the cloning (PIRLNav). None: one rate for all.
    policy_learning_rate: float | None = None

    def __post_init__(self) -> None:
        rules = {
            "clip_coef": (self.clip_coef > 0, "must be > 0"),
            "update_epochs": (self.update_epochs >= 1, "must be >= 1"),
            "num_minibatches": (self.num_minibatches >= 1, "must be >= 1"),
            "learning_rate": (self.learning_rate > 0, "must be > 0"),
            "adam_eps": (self.adam_eps > 0, "must be > 0"),
            "gamma": (0.0 <= self.gamma <= 1.0, "must be in [0, 1]"),
            "gae_lambda": (0.0 <= self.gae_lambda <= 1.0, "must be in [0, 1]"),
            "vf_coef": (self.vf_coef >= 0, "must be >= 0"),
            "ent_coef": (self.ent_coef >= 0, "must be >= 0"),
            "max_grad_norm": (self.max_grad_norm > 0, "must be > 0"),
            "target_kl": (
                self.target_kl is None or self.target_kl > 0,
                "must be > 0, or null for no early stop",
            ),
            "policy_learning_rate": (
                self.policy_learning_rate is None or self.policy_learning_rate > 0,
                "must be > 0, or null for one rate",
            ),
        }
        defaults = {f.name: f.default for f in fields(PPOConfig)}
        for name, (ok, rule) in rules.items():
            if not ok:
                raise ConfigError(f"ppo.{name}={getattr(self, name)} {rule}; the default is {defaults[name]}")


@dataclass
class SSLConfig:
    """SSL hyperparameters; temperature and momentum are Table 3's, the projection is MoCo v2's."""

    weight: float = 1.0  # coefficient of L_SSL added to the PPO loss (the paper does not give one: our choice)
    temperature: float = 0.07  # Table 3
    momentum: float = 0.999  # Table 3
    projection_dim: int = 128  # MoCo v2's output width
    projection_hidden: int = 0  # 0: the encoder's feature width d, as MoCo v2's MLP head

    def __post_init__(self) -> None:
        rules = {
            "weight": (self.weight >= 0, "must be >= 0"),
            "temperature": (self.temperature > 0, "must be > 0"),
            "momentum": (0.0 <= self.momentum <= 1.0, "must be in [0, 1]"),
            "projection_dim": (self.projection_dim >= 1, "must be >= 1"),
            "projection_hidden": (self.projection_hidden >= 0, "must be >= 0 (0 means the encoder width)"),
        }
        defaults = {f.name: f.default for f in fields(SSLConfig)}
        for name, (ok, rule) in rules.items():
            if not ok:
                raise ConfigError(f"ssl.{name}={getattr(self, name)} {rule}; the default is {defaults[name]}")


DEVICE_FIX = 'set device to "cpu", "cuda", "cuda:N" (a GPU index) or "auto" (CUDA when present, else the CPU)'


def check_device(spec: str) -> None:
    """Refuse a ``device`` that names no device. Only the spelling: a config naming CUDA must still load on a
    machine without it (to read a GPU run's config); :func:`resolve_device` checks that CUDA is there."""
    if spec not in ("cpu", "cuda", "auto") and re.fullmatch(r"cuda:\d+", spec) is None:
        raise ConfigError(f"device={spec!r} is not a device; {DEVICE_FIX}")


@dataclass(frozen=True)
class ModelConfig:
    encoder: str = "small_cnn"  # the CPU default; "resnet18_half" is the paper's (section 5.1)
    hidden_size: int = 512
    blind: bool = False  # no vision input: the no-vision baseline
    value_head: str = "scalar"  # or "hl_gauss" (the IceMaze seed's proposed fix)
    critic: str = "state_value"  # IceMaze only: or "seed" (goal heuristic, heading and action only)
    stop_logit_bias: float = 0.0  # ImageNav only: initial STOP logit; < 0 makes the first random walks longer
    init_log_std: float = 0.0  # IceMaze only: initial log std of the Gaussian command head
    # The recurrent core: None is each agent's own (IceMaze an LSTM, ImageNav the paper's GRU); "none" is a
    # feed-forward layer (IceMaze's ablation of memory; ImageNav's frame-level behaviour cloning).
    memory: str | None = None
    # ImageNav only (pipeline/models/imagenav_agent.py): "late" is the paper's goal fusion, "mid" adds a
    # mid-level fusion of goal and observation feature maps; aux_head predicts the goal's distance and bearing.
    goal_fusion: str = "late"
    aux_head: bool = False
    prev_action: bool = False  # ImageNav only: habitat's previous-action embedding as a core input
    # IceMaze only (see pipeline/models/icemaze_agent.py): "bounded" squashes the mean into the command box with
    # one state-independent log std; obs_norm keeps running statistics of goal delta and IMU in the checkpoint;
    # use_images=false drops the rgb/depth branches.
    action_head: str = "seed"
    obs_norm: bool = False
    use_images: bool = True


@dataclass(frozen=True)
class AugmentConfig:
    mode: Literal["episodic", "inconsistent", "none"] = "episodic"  # Table 1 rows 4 (inconsistent) vs 5-8
    strong_in_rl: bool = False  # Figure 5: strong augmentation in the RL pipeline instead of weak

    def __post_init__(self) -> None:
        if self.mode not in AUG_MODES:
            raise ConfigError(f"augment.mode={self.mode!r} is not one of {list(AUG_MODES)}")


@dataclass
class SSLTrainConfig(SSLConfig):
    enabled: bool = False  # Table 1 rows 6 and 8
    batch_size: int = 32  # panoramas per SSL step, drawn from the minibatch's frames

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch_size < 2:
            raise ConfigError(f"ssl.batch_size={self.batch_size} must be >= 2: the other panoramas are negatives")


@dataclass(frozen=True)
class LearnerConfig:
    reward: str = "dense"
    ppo: PPOConfig = field(default_factory=PPOConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    ssl: SSLTrainConfig = field(default_factory=SSLTrainConfig)
    seed: int = 0
    # Where the learner's agent and tensors live; actors always act on the CPU. "auto": CUDA when present.
    device: str = "cpu"
    # The dtype of the learner's encoder convolutions: "bf16" runs them under autocast (1.10-1.27x the update's
    # frames/s on a 2-core AMX CPU with one thread or 2 actively waiting ones, nothing with 2 passive ones; see
    # docs/BENCHMARKS.md). Actors act in float32, so the learner's log-probs then differ from the stored ones by
    # bf16 rounding (docs/ARCHITECTURE.md section 5); fp32 reproduces them.
    precision: Literal["fp32", "bf16"] = "fp32"
    # Intra-op threads of the augmentation's chains of small ops (pipeline/threads.py): "one", what navpipe's
    # OMP_WAIT_POLICY=PASSIVE wants (each op would pay a thread wake-up); "all" pays off where idle threads spin
    # (OMP_WAIT_POLICY=ACTIVE). This setting, not the environment, decides, in a notebook as under navpipe.
    augment_threads: AugmentThreads = "one"

    def __post_init__(self) -> None:
        check_device(self.device)
        if self.precision not in PRECISION_NAMES:
            raise ConfigError(f"precision={self.precision!r} is not one of {list(PRECISION_NAMES)} (default fp32)")
        if self.augment_threads not in AUGMENT_THREADS:
            raise ConfigError(f"augment_threads={self.augment_threads!r} is not one of {list(AUGMENT_THREADS)}")


@dataclass(frozen=True)
class ImitationConfig:
    """Behaviour cloning from stored datasets (``algo: bc``)."""

    datasets: tuple[str, ...] = ()  # dataset folders (or bare names under datasets/) whose actions are the labels
    steps_per_iteration: int = 20  # gradient steps between two checkpoints
    batch_episodes: int = 8  # whole episodes per gradient step
    shuffle_buffer: int = 64  # episodes held for shuffling (bounded memory)
    # The stored field the agent imitates: "action" (what the behaviour policy did: an oracle's episodes), or
    # "info.oracle_action" (ImageNav's oracle label at every step, whatever policy acted: any episodes, DAgger's).
    label: str = "action"
    frames_per_episode: int = 0  # 0: whole episodes; k: k random frames of each (needs model.memory: none)
    action_weight: float = 1.0  # weight of the action NLL; 0 with pairs_per_episode is a pair pretraining
    aux_weight: float = 0.0  # weight of the goal distance/bearing regression (needs model.aux_head: true)
    pairs_per_episode: int = 0  # panorama pairs per batch episode for the distance/bearing head (needs aux_weight)
    # Held-out labelled episodes (e.g. the oracle on the test split): their label accuracy and NLL are logged
    # every iteration as bc/val_accuracy and bc/val_nll, a signal far cheaper and less noisy than playing SR.
    validation_dataset: str | None = None
    validation_episodes: int = 100
    # Decode every labelled episode once and keep it in memory (EpisodeCache) instead of streaming the shards
    # each pass: no decoding in the training loop, and frames_per_episode draws no longer waste the rest of
    # each decoded episode. Costs the dataset's decoded size in RAM (64 px panoramas: ~50 kB a frame).
    in_memory: bool = False
    # Read only the first whole shards of ``datasets`` (in dataset, shard id order) whose episodes add up to at
    # most this many; 0 reads every shard. The size of the labelled set, for curves of SR against labelled frames.
    max_episodes: int = 0

    def __post_init__(self) -> None:
        for name in ("steps_per_iteration", "batch_episodes", "shuffle_buffer"):
            if getattr(self, name) < 1:
                raise ConfigError(f"imitation.{name}={getattr(self, name)} must be >= 1")
        if self.label not in ("action", "info.oracle_action"):
            raise ConfigError(f"imitation.label={self.label!r} must be 'action' or 'info.oracle_action'")
        for name in ("frames_per_episode", "action_weight", "aux_weight", "pairs_per_episode", "max_episodes"):
            if getattr(self, name) < 0:
                raise ConfigError(f"imitation.{name}={getattr(self, name)} must be >= 0")
        if self.pairs_per_episode and not self.aux_weight:
            raise ConfigError("imitation.pairs_per_episode trains the distance/bearing head: set aux_weight > 0")
        if not self.action_weight and not self.aux_weight:
            raise ConfigError("imitation.action_weight and aux_weight are both 0: nothing would be learned")


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger's schedule (Ross et al. 2011), the one every DAgger loop uses: episodes played by checkpoint k let
    the oracle act with probability ``beta_k = max(beta_min, beta0 * decay**k)`` at each step, else checkpoint k."""

    beta0: float = 1.0
    decay: float = 0.5
    beta_min: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.beta_min <= 1.0 and 0.0 <= self.beta0 <= 1.0 and 0.0 <= self.decay <= 1.0):
            raise ConfigError(
                f"dagger.beta0={self.beta0}, decay={self.decay} and beta_min={self.beta_min} must lie in [0, 1]"
            )

    def beta(self, player: int) -> float:
        """The oracle's share of actions in the episodes checkpoint ``player`` plays (0, 1, ...)."""
        return max(self.beta_min, self.beta0 * self.decay**player)
