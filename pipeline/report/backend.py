"""The matplotlib backend the report draws with, chosen when the first figure is drawn (matplotlib is imported
only then, so reading runs and formatting tables stays fast)."""

from __future__ import annotations

import os
import sys


def pyplot():
    """pyplot on the Agg backend (the CLI runs without a display), unless the host already chose a backend: a
    notebook kernel sets MPLBACKEND to its inline backend, and switching that off would hide every figure."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
