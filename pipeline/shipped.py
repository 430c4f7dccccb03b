"""The configs and models that ship with navpipe, found from any working directory.

A wheel carries the repository's ``configs/`` and ``models/`` as package data under ``pipeline/data/configs`` and
``pipeline/data/models`` (pyproject.toml maps the two folders there; nothing in the repository moves). A checkout or
an editable install reads the repository's own folders. A path that exists relative to the working directory always
wins: only a relative path that does not exist is looked up among the shipped ones, so ``--checkpoint imagenav``,
``--checkpoint models/imagenav``, ``--config train/demo`` and ``--config configs/train/demo.yaml`` work anywhere.
"""

from __future__ import annotations

from pathlib import Path

KINDS = ("configs", "models")


def shipped_root(kind: str) -> Path:
    """The folder of shipped ``kind`` (configs or models): the wheel's package data, else the checkout's."""
    package = Path(__file__).resolve().parent
    inside = package / "data" / kind
    return inside if inside.is_dir() else package.parent / kind


def shipped_names(kind: str) -> list[str]:
    """What a user may name: configs as ``train/demo`` (no ``.yaml``), models by folder (``imagenav``)."""
    root = shipped_root(kind)
    if not root.is_dir():
        return []
    if kind == "configs":
        return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))
    return sorted(p.name for p in root.iterdir() if (p / "meta.json").is_file())


def find_shipped(path: str | Path, kind: str) -> Path | None:
    """The shipped file or folder a relative path names, with or without its ``configs/``/``models/`` prefix (and,
    for configs, without ``.yaml``); None when none matches. An absolute path or one with ``..`` never matches."""
    parts = Path(path).parts
    if not parts or Path(path).is_absolute() or ".." in parts:
        return None
    if parts[0] == kind:
        parts = parts[1:]
    if not parts:
        return None
    found = shipped_root(kind).joinpath(*parts)
    candidates = [found, found.parent / f"{found.name}.yaml"] if kind == "configs" else [found]
    return next((c for c in candidates if c.exists()), None)


def local_or_shipped(path: str | Path, kind: str) -> Path:
    """``path`` itself when it exists (or nothing shipped matches it), else the shipped one it names."""
    path = Path(path)
    if path.exists():
        return path
    return find_shipped(path, kind) or path


def shipped_hint(kind: str) -> str:
    """``shipped KIND: a, b, c`` for an error line about a name that matched nothing."""
    names = shipped_names(kind)
    return f"shipped {kind}: {', '.join(names)}" if names else f"no shipped {kind} were found"
