"""Gymnasium environments. They know nothing of datasets or learners: everything an analysis needs is in
``info`` or the episode metadata."""

import gymnasium

IMAGENAV_ID = "navpipe/ImageNav-v0"
ICEMAZE_ID = "navpipe/IceMaze-v0"


def register_envs() -> None:
    """Register both envs once; entry points are strings so importing the package stays cheap."""
    registry = gymnasium.envs.registry
    if IMAGENAV_ID not in registry:
        gymnasium.register(
            IMAGENAV_ID,
            entry_point="pipeline.envs.imagenav.env:ImageNavEnv",
            # gym.make_vec(..., vectorization_mode="vector_entry_point"): N worlds as arrays, one render per scene
            vector_entry_point="pipeline.envs.imagenav.vector:ImageNavVectorEnv",
        )
    if ICEMAZE_ID not in registry:
        gymnasium.register(ICEMAZE_ID, entry_point="pipeline.envs.icemaze.env:IceMazeEnv")
