"""Configs are plain dataclasses, loaded from YAML and overridden with dotted ``key=value`` pairs.

Every stage resolves its config with :func:`load_config`, validates it in ``__post_init__`` (so a bad value fails
at construction with a message naming the field), and writes the resolved result next to its outputs with
:func:`save_config`, so a run can always be traced back to exactly what it ran with.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import io
import json
import textwrap
import tokenize
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from pipeline.errors import NavpipeError

T = TypeVar("T")


class ConfigError(NavpipeError, ValueError):
    """A config value or file is wrong; the message names the field and the fix."""


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """The parser's own words and position (line/column counted from 1), without its multi-line excerpt."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else problem


def parse_yaml(text: str, where: str) -> Any:
    """``yaml.safe_load`` that raises a ConfigError naming ``where`` (a file or an override) instead of a trace."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where} is not valid YAML ({_yaml_problem(exc)}); fix its syntax") from None


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """A YAML config file's top-level mapping (an empty file is an empty mapping), or a ConfigError saying why not.
    A relative path that does not exist may name a shipped config (``train/demo``, ``configs/train/demo.yaml``)."""
    from pipeline.shipped import local_or_shipped, shipped_hint

    path = local_or_shipped(path, "configs")
    if not path.is_file():
        raise ConfigError(
            f"config file {path} does not exist; pass a YAML file or a shipped config ({shipped_hint('configs')})"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} cannot be read ({exc}); pass a readable YAML text file") from None
    loaded = parse_yaml(text, f"config file {path}")
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(
            f"config file {path} must hold a mapping of keys at the top level, not {type(loaded).__name__}"
        )
    return loaded


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a config dataclass (tuples become lists), ready for YAML or JSON."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _coerce(value: Any, tp: Any, name: str) -> Any:
    """Turn a YAML/CLI value into the field's declared type, or raise a ConfigError naming the field."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], name)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if isinstance(value, bool) and {"on", "off"} <= set(choices):
            value = "on" if value else "off"  # YAML 1.1 reads a bare on/off as a boolean: take it back
        if value not in choices:
            raise ConfigError(f"{name}={value!r} is not one of {list(choices)}; pick one of those")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{name} must be a mapping of {tp.__name__} fields, got {value!r}")
        return from_dict(tp, value, prefix=f"{name}.")
    if origin in (tuple, list):
        if isinstance(value, str):
            value = parse_yaml(value, f"{name}={value}") if value.strip().startswith("[") else value.split(",")
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        args = typing.get_args(tp)
        elem = args[0] if args else Any
        items = [_coerce(v, elem, f"{name}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if tp is bool:
        if isinstance(value, str):
            low = value.lower()
            if low in ("true", "1", "yes", "on"):
                return True
            if low in ("false", "0", "no", "off"):
                return False
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    if tp in (int, float):
        if isinstance(value, bool):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        try:
            number = tp(value) if not isinstance(value, str) else tp(float(value)) if tp is int else tp(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be a number ({tp.__name__}), got {value!r}") from None
        if tp is int and isinstance(value, float | str) and float(value) != number:
            raise ConfigError(f"{name} must be a whole number, got {value!r}")
        return number
    if tp is str:
        if not isinstance(value, str | int | float):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return str(value)
    return value


def _renamed(cls: type, data: dict[str, Any], prefix: str) -> dict[str, Any]:
    """``data`` as ``cls`` reads it now, so that a config stored before a field changed (a run folder's
    config.yaml, a checkpoint's meta) still loads and resumes:

    - ``cls.RENAMED_FIELDS`` (old name -> new name): a former name is read as the field's name now;
    - ``cls.FORMER_FIELDS`` (name -> (the value it always had, what is read instead)): a field that is read from
      elsewhere now is dropped at that value, and refused at any other (which would no longer be obeyed).
    """
    renamed = getattr(cls, "RENAMED_FIELDS", {})
    former = getattr(cls, "FORMER_FIELDS", {})
    if not any(k in renamed or k in former for k in data):
        return data
    data = dict(data)
    for old, new in renamed.items():
        if old in data:
            if new in data:
                raise ConfigError(f"{prefix}{old} is the former name of {prefix}{new}: give {prefix}{new} only")
            data[new] = data.pop(old)
    for name, (value, instead) in former.items():
        if name in data and data.pop(name) != value:
            raise ConfigError(f"{prefix}{name} is no longer set here ({instead} is used instead): leave it out")
    return data


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build a config dataclass from a nested dict; unknown keys are errors, not silently ignored."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    data = _renamed(cls, data, prefix)
    unknown = sorted(set(data) - names)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(names), n=1, cutoff=0.6)
        hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
        raise ConfigError(
            f"unknown config key(s) {[prefix + k for k in unknown]} for {cls.__name__}{hint}; "
            f"valid keys are {sorted(prefix + n for n in names)}"
        )
    kwargs = {k: _coerce(v, hints[k], prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{cls.__name__}: {exc}") from None


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``a.b.c=value`` strings to a nested dict (values parsed as YAML scalars)."""
    data = json.loads(json.dumps(data))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key.sub=value")
        key, raw = item.split("=", 1)
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part} is not a section")
        node[parts[-1]] = parse_yaml(raw, f"override {item!r}") if raw != "" else ""
    return data


def load_config(cls: type[T], path: str | Path | None = None, overrides: list[str] | None = None) -> T:
    """Defaults of ``cls``, updated by a YAML file, then by dotted overrides; validated on construction.

    Only the keys given reach ``cls``: a default that depends on other fields (a run's reward on its env) is
    settled by ``cls`` itself, not fixed beforehand by a default instance."""
    data: dict[str, Any] = {}
    if path is not None:
        data = merge(data, read_yaml_mapping(path))
    data = apply_overrides(data, overrides or [])
    return from_dict(cls, data)


def merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``update`` over ``base``, mapping by mapping: a nested key given leaves its siblings as they were."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def save_config(cfg: Any, path: str | Path) -> Path:
    """Write the resolved config as YAML (the record of what a run actually used)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return path


# ---------------------------------------------------------------------------------------- overrides and --help
def route_overrides(items: list[str], cls: type, env_cls: type | None) -> list[str]:
    """Trailing ``key=value`` items as dotted overrides of ``cls``, the one rule every command follows.

    A key names a field of ``cls`` first (``ppo.learning_rate=3e-4``). Where ``cls`` embeds an env config
    (an ``env_config`` field), a key that is instead a field of ``env_cls`` is that env field (``resolution=32``
    is ``env_config.resolution=32``, which works as well); where ``cls`` is the env config itself, the
    ``env_config.`` prefix is dropped. Any other key is a ConfigError naming both classes.
    """
    own = {f.name for f in dataclasses.fields(cls)}
    env = {f.name for f in dataclasses.fields(env_cls)} if env_cls is not None else set()
    embeds = "env_config" in own
    out = []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. seed=1 or ppo.learning_rate=3e-4)")
        key = item.split("=", 1)[0].strip()
        if not embeds and key.startswith("env_config."):
            item, key = item[len("env_config.") :], key[len("env_config.") :]
        head = key.split(".")[0]
        if head in own:
            out.append(item)
        elif embeds and head in env:
            out.append(f"env_config.{item}")
        else:
            where = cls.__name__ + (f" nor of {env_cls.__name__}" if embeds and env_cls is not None else "")
            close = nearest_key(key, [*dotted_fields(cls), *(dotted_fields(env_cls) if embeds and env_cls else [])])
            hint = f" (did you mean {close}?)" if close else ""
            raise ConfigError(f"override {item!r}: {head} is not a field of {where}{hint}; --help lists the fields")
    return out


def dotted_fields(cls: type, prefix: str = "") -> list[str]:
    """Every field of ``cls`` by its dotted name, nested config dataclasses' fields included (``ppo.gamma``)."""
    hints, out = typing.get_type_hints(cls), []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        out += dotted_fields(tp, f"{prefix}{f.name}.") if dataclasses.is_dataclass(tp) else [prefix + f.name]
    return out


def nearest_key(key: str, names: list[str]) -> str | None:
    """The dotted name nearest ``key``: the closest whole name, else the one whose last part is closest to
    ``key``'s (``epochz`` is nearest ``probe.epochs``); None when none is near."""
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    if close:
        return close[0]
    leaves = {name.rsplit(".", 1)[-1]: name for name in reversed(names)}  # the first of a repeated leaf
    close = difflib.get_close_matches(key.rsplit(".", 1)[-1], list(leaves), n=1, cutoff=0.6)
    return leaves[close[0]] if close else None


def field_docs(cls: type) -> dict[str, str]:
    """Each field's comment in its dataclass's source (the comment lines just above it and the one trailing it),
    inherited fields included, so ``--help`` says what the code's own comments say instead of a second copy."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(_class_field_docs(klass))
    return docs


def _class_field_docs(klass: type) -> dict[str, str]:
    """The field comments of one class body (an empty dict when its source cannot be read)."""
    try:
        source = textwrap.dedent(inspect.getsource(klass))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    comments = {
        tok.start[0]: tok.string.lstrip("#").strip()
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT
    }
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, n = [], node.lineno - 1
        while n >= 1 and n in comments and lines[n - 1].lstrip().startswith("#"):
            above.insert(0, comments[n])
            n -= 1
        trailing = [comments[i] for i in range(node.lineno, node.end_lineno + 1) if i in comments]
        docs[node.target.id] = " ".join(above + trailing)
    return docs


def _type_name(tp: Any) -> str:
    """A field's type as a reader writes it: ``int``, ``str | None``, ``dense | sparse``."""
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return " | ".join(str(c) for c in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "None"
    if origin is not None:
        args = ", ".join("..." if a is Ellipsis else _type_name(a) for a in typing.get_args(tp))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _default_text(f: dataclasses.Field) -> str:
    """A field's default as an override or a YAML file writes it."""
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    return json.dumps(value, default=str)  # JSON is YAML: a config file or an override takes it as written


def config_help(cls: type, prefix: str = "", width: int = 120) -> list[str]:
    """One entry per field of ``cls`` (nested config dataclasses by their dotted names): name, type, default,
    and the comment that explains it in the source."""
    hints, docs, out = typing.get_type_hints(cls), field_docs(cls), []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += config_help(tp, f"{prefix}{f.name}.", width)
            continue
        out.append(f"  {prefix}{f.name}: {_type_name(tp)} = {_default_text(f)}")
        if docs.get(f.name):
            out += textwrap.wrap(docs[f.name], width, initial_indent=" " * 6, subsequent_indent=" " * 6)
    return out
