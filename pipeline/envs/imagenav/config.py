"""The ImageNav task's configuration: every field that defines an episode, its checks, and the scene splits.

Its own module, below the rules (:mod:`.rules`), the single env (:mod:`.env`) and the vector env (:mod:`.vector`),
which all read this one definition.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from pipeline.config import ConfigError, from_dict
from pipeline.envs.imagenav.apartment import LayoutConfig
from pipeline.envs.imagenav.episodes import DIFFICULTIES
from pipeline.envs.rendering import GEOM_DETAIL

REWARDS = ("dense", "sparse")  # eq. 2 and eq. 3 (paper section 4.2); the rules compute both
# Versioned scene splits: how many training scenes each adds after the test block. The test scenes are the same
# ids in every version, so test-v1 and every evaluation stay comparable; v1 is the paper's 72 + 14, v2 draws
# training episodes from 2000 procedural apartments (for imitation from stored oracle labels: docs/RESULTS.md).
SCENE_SPLITS: dict[str, int] = {"v1": 0, "v2": 2000 - 72}
# The validation scenes: a block of num_test_scenes ids far above every training block a split version adds, so
# no version's training scenes reach them. Choices between runs are made on them (val-v1), never on test-v1.
VAL_FIRST_SCENE = 100_000
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class ImageNavConfig:
    """Everything that defines the task. Defaults follow the paper except the 64 px views (paper: 128)."""

    # Fields added after datasets were first written, with the value that means what a config meant before the
    # field existed. Resolved configs leave them out at that value, so older datasets stay appendable and their
    # runs resumable (the store hashes the resolved config: pipeline/actors/envs.py resolve_env_config).
    LATER_FIELDS: ClassVar[dict[str, Any]] = {
        "scene_split": "v1", "renderer": "gl", "geom_detail": "full", "goal_swap": 0, "episode_subset": None,
    }  # fmt: skip

    resolution: int = 64  # pixels per side of each of the 4 square views
    reward: Literal["dense", "sparse"] = "dense"
    split: Literal["train", "val", "test"] = "train"
    difficulty: Literal["easy", "medium", "hard", "any"] = "any"
    # Start-distance band in metres replacing the difficulty's (e.g. (1.0, 3.0) to also train on goals nearer
    # than EASY); episodes are labelled with the paper's bin of their distance. None: the difficulty's band.
    start_distance: tuple[float, float] | None = None
    max_steps: int = 500
    success_distance: float = 1.0
    forward_step: float = 0.25
    turn_degrees: float = 10.0
    agent_radius: float = 0.18
    eye_height: float = 1.25
    slide: bool = False  # slide along walls instead of stopping dead on a blocked step
    scene_seed: int = 0
    num_train_scenes: int = 72  # paper: 72 Gibson training scenes, 14 test scenes
    num_test_scenes: int = 14
    scene_split: Literal["v1", "v2"] = "v1"  # SCENE_SPLITS: v2 adds training scenes after the test block
    episode_set: str | None = None  # "test-v1" or a path: play a fixed episode set in order
    # A control for an episode set: episode j shows the goal panorama of episode j + goal_swap (another place,
    # mostly another apartment) while success is still judged at its own goal. A policy that uses its goal image
    # falls to a random policy's SR. 0: every episode shows its own goal.
    goal_swap: int = 0
    # A subset of an episode set, in play order: seed index j plays the set's episode episode_subset[j] (navpipe
    # eval --episodes N below the set's size draws a stratified one). None: seed index j plays episode j.
    episode_subset: tuple[int, ...] | None = None
    success_reward: float = 2.5
    slack_reward: float = -0.01
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    # "gl": MuJoCo's OpenGL renderer, one panorama per call; "warp": MuJoCo Warp's batch ray caster
    # (pipeline/envs/warp_rendering.py), which renders a vector env's worlds in one launch, on CPU or CUDA.
    renderer: Literal["gl", "warp"] = "gl"
    # GL's tessellation of boxes and cylinders (pipeline/envs/rendering.py GEOM_DETAIL): "low" renders a 64 px
    # panorama several times faster on a CPU for nearly the same pixels. Warp ignores it.
    geom_detail: Literal["full", "low"] = "full"

    def __post_init__(self) -> None:
        checks = [
            (self.resolution >= 8, f"resolution={self.resolution} must be at least 8 pixels (default 64)"),
            (self.resolution <= 1024, f"resolution={self.resolution} must be at most 1024 pixels"),
            (self.max_steps >= 1, f"max_steps={self.max_steps} must be at least 1 (paper: 500)"),
            (
                self.success_distance > 0,
                f"success_distance={self.success_distance} must be positive (paper: 1.0)",
            ),
            (self.forward_step > 0, f"forward_step={self.forward_step} must be positive (paper: 0.25)"),
            (
                0 < self.turn_degrees < 180,
                f"turn_degrees={self.turn_degrees} must be in (0, 180) (paper: 10)",
            ),
            (
                0 < self.agent_radius < 0.5,
                f"agent_radius={self.agent_radius} must be in (0, 0.5) m (default 0.18)",
            ),
            (
                0.2 <= self.eye_height < self.layout.wall_height,
                f"eye_height={self.eye_height} must be below the walls",
            ),
            (self.num_train_scenes >= 1, f"num_train_scenes={self.num_train_scenes} must be at least 1"),
            (self.num_test_scenes >= 1, f"num_test_scenes={self.num_test_scenes} must be at least 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)
        if self.geom_detail not in GEOM_DETAIL:
            raise ConfigError(f"geom_detail={self.geom_detail!r} is not one of {list(GEOM_DETAIL)}")
        if self.renderer not in ("gl", "warp"):
            raise ConfigError(f"renderer={self.renderer!r} is not one of ['gl', 'warp']")
        if self.reward not in REWARDS:
            raise ConfigError(f"reward={self.reward!r} is not one of {list(REWARDS)}")
        if self.scene_split not in SCENE_SPLITS:
            raise ConfigError(f"scene_split={self.scene_split!r} is not one of {list(SCENE_SPLITS)}")
        if self.split not in SPLITS:
            raise ConfigError(f"split={self.split!r} is not one of {list(SPLITS)}")
        last_training = self.num_train_scenes + self.num_test_scenes + SCENE_SPLITS[self.scene_split]
        if last_training > VAL_FIRST_SCENE:
            raise ConfigError(
                f"num_train_scenes={self.num_train_scenes} and num_test_scenes={self.num_test_scenes} reach the "
                f"validation scenes (ids from {VAL_FIRST_SCENE}); use fewer scenes"
            )
        if self.difficulty not in (*DIFFICULTIES, "any"):
            raise ConfigError(f"difficulty={self.difficulty!r} is not one of {[*DIFFICULTIES, 'any']}")
        if self.goal_swap and not self.episode_set:
            raise ConfigError(f"goal_swap={self.goal_swap} swaps goals within an episode set; set episode_set too")
        if self.episode_subset is not None:
            self._check_episode_subset()
        if self.start_distance is not None:
            band = tuple(self.start_distance)
            if len(band) != 2 or not 0 <= band[0] < band[1]:
                raise ConfigError(
                    f"start_distance={self.start_distance!r} must be [low, high] metres with 0 <= low < high,"
                    " e.g. [1.0, 3.0]; leave it unset to use the difficulty's band"
                )
            object.__setattr__(self, "start_distance", (float(band[0]), float(band[1])))

    def _check_episode_subset(self) -> None:
        """A subset names distinct episodes of a set (whether the set holds them, the env checks on reading it)."""
        subset = tuple(int(i) for i in self.episode_subset)
        if not self.episode_set:
            raise ConfigError("episode_subset picks episodes of an episode set; set episode_set too, or leave it out")
        if not subset or min(subset) < 0 or len(set(subset)) != len(subset):
            raise ConfigError(
                "episode_subset must list distinct episode indices of the set, each at least 0 (at least one); "
                "leave it out to play the whole set"
            )
        object.__setattr__(self, "episode_subset", subset)

    def scene_ids(self, split: str | None = None) -> tuple[int, ...]:
        """Train, validation and test scenes are disjoint sets of ids, all derived from ``scene_seed``: test is the
        block after the first ``num_train_scenes``, a later split version adds training ids after that block, and
        validation is ``num_test_scenes`` ids from :data:`VAL_FIRST_SCENE`, above every training block."""
        split = split or self.split
        test_end = self.num_train_scenes + self.num_test_scenes
        if split == "val":
            return tuple(range(VAL_FIRST_SCENE, VAL_FIRST_SCENE + self.num_test_scenes))
        if split == "train":
            extra = range(test_end, test_end + SCENE_SPLITS[self.scene_split])
            return (*range(self.num_train_scenes), *extra)
        return tuple(range(self.num_train_scenes, test_end))


def make_config(config: ImageNavConfig | dict | None = None, **overrides: Any) -> ImageNavConfig:
    """Accept a config, a (nested) dict, or keyword overrides, as ``gymnasium.make`` passes them."""
    if config is None:
        config = ImageNavConfig()
    elif isinstance(config, dict):
        config = from_dict(ImageNavConfig, config)
    elif not isinstance(config, ImageNavConfig):
        raise ConfigError(f"config must be an ImageNavConfig or a dict, got {type(config).__name__}")
    if overrides:
        data = dataclasses.asdict(config)
        data.update(overrides)
        config = from_dict(ImageNavConfig, data)
    return config
