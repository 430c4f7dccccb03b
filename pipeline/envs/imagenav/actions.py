"""ImageNav's discrete actions (paper section 3): the one definition of their ids and names.

It imports nothing, so the agent (:mod:`pipeline.models.imagenav_agent`), the render-free stand-in
(:mod:`pipeline.envs.synthetic`) and Table 1's action statistics (:mod:`pipeline.metrics`) use the env's ids
without loading the env; :mod:`pipeline.envs.imagenav.env` re-exports them.
"""

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
ACTION_NAMES = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT")
NUM_ACTIONS = len(ACTION_NAMES)
