"""File names made from free text (run names, episode ids, probe row names): the one slug helper."""

from __future__ import annotations

import re


def slug(text: str, fallback: str = "file") -> str:
    """``text`` as one safe file-name component: every run of characters other than ASCII letters, digits, ``_``,
    ``.`` and ``-`` becomes one ``_``; leading and trailing ``_`` and ``.`` are dropped (so never ``..`` or a
    hidden file), and ``fallback`` stands in when nothing is left."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.") or fallback
