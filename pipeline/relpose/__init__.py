"""Relative pose from two panoramas: where panorama B was taken, seen from panorama A.

A model of its own, trained from pairs of stored frames (any two frames of one scene are a labelled pair, from
their stored poses), and the controller that navigates ImageNav by it:

- :mod:`.geometry`: the pair labels from two poses, and the panorama strip whose columns wrap around;
- :mod:`.model`: the strip encoder and three ways to fuse A and B (late, mid, correlation over circular shifts);
- :mod:`.pairs`: frames of stored datasets held per scene, and batches that score every pair among them;
- :mod:`.train`: the training stage (``navpipe relpose``), its metrics and checkpoints;
- :mod:`.controller`: a policy that turns toward the estimated goal, walks, gets around walls and stops.

It imports envs, store and models, and nothing from checkpoints/, actors/ or training/ above it but the policy
protocol (its training stage, :mod:`.train`, sits above checkpoints/: it writes checkpoints).
"""
