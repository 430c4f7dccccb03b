"""Learner-side models: visual encoders, the ImageNav and IceMaze agents, value heads, and the relative-pose
network and the policy over it."""

from pipeline.models.encoders import ENCODERS, ResNet18Half, SmallCNN, build_encoder
from pipeline.models.icemaze_agent import IceMazeAgent
from pipeline.models.imagenav_agent import ImageNavAgent
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.models.value_heads import HLGaussValueHead, ScalarValueHead, build_value_head

# Every class a checkpoint may hold, by the name its meta.json records (the one list; checkpoints rebuild from it).
AGENT_CLASSES: dict[str, type] = {cls.__name__: cls for cls in (ImageNavAgent, IceMazeAgent, RelPoseNet, RelPoseAgent)}

__all__ = [
    "AGENT_CLASSES",
    "ENCODERS",
    "HLGaussValueHead",
    "IceMazeAgent",
    "ImageNavAgent",
    "RelPoseAgent",
    "RelPoseNet",
    "ResNet18Half",
    "ScalarValueHead",
    "SmallCNN",
    "build_encoder",
    "build_value_head",
]
