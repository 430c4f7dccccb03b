"""A ``navpipe train`` run: the loop, its evaluations and checkpoints, and the same run under torchrun.

- :mod:`.loop`: :class:`~pipeline.training.loop.Run` and its :class:`~pipeline.training.loop.TrainConfig`, a run
  folder's collect -> update -> checkpoint -> evaluate iterations (with curriculum, overlap, DAgger, resume);
- :mod:`.evaluate`: held-out SR / SPL of a checkpoint (``navpipe eval`` and the loop's evaluations);
- :mod:`.distributed_run`: the run under torchrun, rank 0 collecting, evaluating and writing;
- :mod:`.ranks`, :mod:`.rank_episodes`, :mod:`.ddp`: the ranks' process group, each rank's share of the
  episodes, and the learner whose gradients are summed over ranks.

It sits above the actors (its loop runs a collection per iteration), ``pipeline/algos/`` (the updates) and
``pipeline/checkpoints/`` (what it writes) (docs/ARCHITECTURE.md section 2).
"""
