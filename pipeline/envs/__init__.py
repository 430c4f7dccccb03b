"""Gymnasium environments. They know nothing of datasets or learners: everything an analysis needs is in
``info`` or the episode metadata."""

import gymnasium

# v1: each panorama camera has its 90-degree field of view (v0's had MuJoCo's default 45 degrees, half the
# circle). Only v1 can be made; v0 datasets stay readable (the store keeps v0's layout).
IMAGENAV_ID = "navpipe/ImageNav-v1"
IMAGENAV_V0_ID = "navpipe/ImageNav-v0"
ICEMAZE_ID = "navpipe/IceMaze-v0"
SYNTHETIC_ID = "navpipe/SyntheticImageNav-v0"  # ImageNav's render-free stand-in (pipeline/envs/synthetic.py)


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
