"""The next iteration's collection, played in a thread while the learner updates (``overlap: true``)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path


class BackgroundCollection:
    """One collection running in a thread while the learner updates (``overlap``). Its actors are spawned
    processes, so the thread itself only waits on them; ``wait`` joins it and re-raises what it raised."""

    def __init__(self, collect_for: Callable[[int, Path], None], version: int, checkpoint: Path) -> None:
        self.error: BaseException | None = None
        args = (collect_for, version, checkpoint)
        self.thread = threading.Thread(target=self._run, args=args, name="collect-ahead", daemon=True)
        self.thread.start()

    def _run(self, collect_for: Callable[[int, Path], None], version: int, checkpoint: Path) -> None:
        try:
            collect_for(version, checkpoint)
        except BaseException as exc:  # handed to the training thread, which stops on it
            self.error = exc

    def wait(self) -> None:
        self.thread.join()
        if self.error is not None:
            raise self.error
