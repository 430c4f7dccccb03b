"""The one entry point, ``navpipe``: each subcommand lives in its own module of this package.

A command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``: it parses
arguments and calls one stage. A command with a config also exposes ``config_sections()``, the config dataclasses
its ``--help`` lists field by field (:data:`OVERRIDE_RULE` says how trailing ``key=value`` arguments reach them).
Stages are wired in two places: here, where each subcommand runs one stage on what another stored (``collect`` ->
``train``/``eval`` -> ``probe`` -> ``report``), and in the training loop (``pipeline/training/loop.py``), which runs
a collection of actors per iteration and then the learner on its shards (docs/ARCHITECTURE.md, section 2).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

# One line per subcommand, in the order `navpipe --help` lists them.
COMMANDS = (
    "demo",
    "render",
    "episodes",
    "collect",
    "validate",
    "export",
    "train",
    "relpose",
    "relpose_agent",
    "eval",
    "probe",
    "report",
)


OVERRIDE_RULE = """\
Overrides: trailing key=value arguments (before, between or after the flags) set fields of this command's config,
dotted for nested ones (iterations=20 ppo.learning_rate=3e-4); values are YAML (formats=[mcap]
layout={max_rooms: 5}). Where the config holds an env config, its fields are env_config.<field>
(env_config.resolution=32), and a key that is not a field of the command's config but of the env's may drop the
prefix (resolution=32). Overrides apply over the --config file and the command's flags. A command without a config
(validate, export, report, demo) refuses them."""

NO_OVERRIDES = "Overrides: none. This command has no config, so it refuses trailing key=value arguments."

# (title, dotted prefix, config dataclass) for each block of fields a command's --help lists.
Sections = list[tuple[str, str, type]]


class ConfigHelp(argparse.Action):
    """``-h/--help`` that ends with the override rule and every config field. The fields are listed only when
    help is asked for: listing them imports the config classes (and the env modules behind them)."""

    def __init__(self, option_strings: list[str], dest: str, sections: Callable[[], Sections] | None = None):
        super().__init__(option_strings, argparse.SUPPRESS, nargs=0, default=argparse.SUPPRESS, help="show this help")
        self.sections = sections

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, values: Any, option: Any = None) -> None:
        parser.epilog = config_epilog(self.sections)
        parser.print_help()
        parser.exit()


def config_epilog(sections: Callable[[], Sections] | None) -> str:
    """The override rule, then each section's fields with type, default and meaning."""
    from pipeline.config import config_help

    if sections is None:
        return NO_OVERRIDES
    blocks = [OVERRIDE_RULE]
    for title, prefix, cls in sections():
        blocks.append("\n".join([f"{title}:", *config_help(cls, prefix)]))
    return "\n\n".join(blocks)


def env_sections(names: tuple[str, ...]) -> Sections:
    """One help section of env_config.<field>s per env (the env config the command embeds)."""
    from pipeline.actors.envs import env_entry

    out = []
    for name in names:
        cls = env_entry(name).load_config_class()
        out.append((f"env_config fields with env={name} ({cls.__name__})", "env_config.", cls))
    return out


def chosen_env(cls: type, path: str | None, items: list[str]) -> str:
    """The env a config will name: its last env= override, else its --config file's, else the default."""
    from pipeline.config import read_yaml_mapping

    for item in reversed(items):
        key, _, value = item.partition("=")
        if key.strip() == "env":
            return value.strip()
    if path is not None and "env" in (loaded := read_yaml_mapping(path)):
        return str(loaded["env"])
    return cls().env


def env_config_class(env: str) -> type:
    """The config dataclass of the registry's env ``env``; a name it does not know is an error listing the envs,
    before any override is read against a config that does not exist."""
    from pipeline.actors.envs import env_entry

    return env_entry(env).load_config_class()


def refuse_overrides(command: str, items: list[str]) -> None:
    """A command with no config stops on trailing key=value arguments instead of ignoring them."""
    from pipeline.errors import NavpipeError

    if items:
        raise NavpipeError(f"{command} has no config and takes no key=value overrides; drop {items[0]!r}")


def run_stage(
    args: argparse.Namespace, cls: type, train: Callable[..., Path], load_run_config: Callable, default_run: str
) -> int:
    """The one way a training stage's command starts or resumes its run (relpose, relpose-agent): ``--resume RUN``
    with the saved config, else a new ``--run`` from ``--config`` and overrides (env fields routed as always)."""
    from pipeline.config import load_config, route_overrides
    from pipeline.errors import NavpipeError

    if args.resume:
        if args.config or args.run or args.overrides:
            raise NavpipeError("--resume continues a run with its saved config; drop --config, --run and overrides")
        root = Path(args.resume)
        last = train(load_run_config(root), root, show_progress=not args.quiet, resume=True)
    else:
        cfg = load_config(cls, args.config, route_overrides(args.overrides, cls, env_config_class("imagenav")))
        root = Path(args.run or default_run)
        last = train(cfg, root, show_progress=not args.quiet)
    print(f"run {root}: last checkpoint {last}; logs in {root / 'logs.jsonl'}")
    return 0


def looks_like_override(arg: str) -> bool:
    """``key=value`` with a dotted key, and no such path: what a user means as an override."""
    key = arg.split("=", 1)[0]
    return "=" in arg and key.replace(".", "").replace("_", "").isalnum() and not Path(arg).exists()


class UsageError(Exception):
    """A command line argparse refuses: the parser's prog and argparse's message, for :func:`usage_line`."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog, self.message = prog, message


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose refusals reach :func:`main` as a :class:`UsageError` (one line there) instead of
    its usage text and an exit; its subcommands' parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(self.prog, message)


def usage_line(exc: UsageError) -> str:
    """One line for what argparse refused, naming what was given and what it could be."""
    ambiguous = re.fullmatch(r"ambiguous option: (\S+?)(=.*)? could match (.+)", exc.message)
    if ambiguous:
        given, matches = ambiguous.group(1), ambiguous.group(3).split(", ")
        could = ", ".join(matches[:-1]) + f" or {matches[-1]}"
        return f"{exc.prog}: error: {given!r} is the start of several flags ({could}); spell out the one you mean"
    return f"{exc.prog}: error: {exc.message}; {exc.prog} --help lists the arguments"


def unknown_command(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """One line for a first argument that is no command, with the nearest one; None when it is one (or absent)."""
    import difflib

    command = next((a for a in argv if not a.startswith("-")), None)
    names = list(_subcommands(parser).choices)
    if command is None or command in names:
        return None
    close = difflib.get_close_matches(command, names, n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return f"navpipe: error: unknown command {command!r}{hint}; navpipe --help lists the commands"


def _subcommands(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    return next(a for a in parser._subparsers._group_actions if isinstance(a, argparse._SubParsersAction))


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="navpipe",
        description="Data-centric pipeline for visual navigation: collect -> train -> probe -> report.",
        epilog=OVERRIDE_RULE + " `navpipe COMMAND --help` lists a command's config fields.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"pipeline.cli.{name}")
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
            add_help=False,
        )
        p.add_argument("-h", "--help", action=ConfigHelp, sections=getattr(module, "config_sections", None))
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# What to do about an OSError no stage turned into a NavpipeError (a path the user typed, a full disk).
OS_ERROR_FIXES = {
    errno.ENOSPC: "free space on that disk (or write to another one) and rerun",
    errno.EDQUOT: "free space on that disk (or write to another one) and rerun",
    errno.ENAMETOOLONG: "use a shorter path (at most 255 characters per folder or file name)",
    errno.EACCES: "pick a folder you may write, or ask for its permissions",
    errno.EPERM: "pick a folder you may write, or ask for its permissions",
    errno.EROFS: "pick a folder on a writable disk",
    errno.ENOTDIR: "a part of the path is a file, not a folder: pick another path",
    errno.EEXIST: "pick a path that does not exist yet",
}


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: what failed, on which path, and the fix."""
    where = f" ({exc.filename})" if exc.filename else ""
    fix = OS_ERROR_FIXES.get(exc.errno, "check the paths given and rerun")
    return f"{exc.strerror or exc}{where}; {fix}"


def refuse_unknown_flags(parser: argparse.ArgumentParser, command: str, unknown: list[str]) -> int:
    """One line naming the subcommand, the first unknown flag and its nearest known one; exit 2 as argparse."""
    import difflib

    sub = _subcommands(parser)
    known = {o.lstrip("-"): o for action in sub.choices[command]._actions for o in action.option_strings}
    close = difflib.get_close_matches(unknown[0].split("=", 1)[0].lstrip("-"), list(known), n=1, cutoff=0.6)
    hint = f" (did you mean {known[close[0]]}?)" if close else ""
    print(f"navpipe {command}: error: unknown argument {unknown[0]!r}{hint}; navpipe {command} --help lists them",
          file=sys.stderr)  # fmt: skip
    return 2


def main(argv: list[str] | None = None) -> int:
    # MUJOCO_GL is set by pipeline/__init__.py, which ran before this module. Idle OpenMP threads must sleep,
    # not spin: on 2 cores shared with other jobs, 2 threads under OpenMP's default (spinning) wait made a small
    # learner update 17x slower than passive waiting (docs/BENCHMARKS.md, "Learner"). Read once when torch
    # loads, so it is set before any stage imports torch.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from pipeline.errors import NavpipeError

    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if (line := unknown_command(parser, argv)) is not None:
        print(line, file=sys.stderr)
        return 2
    try:
        args, unknown = parser.parse_known_args(argv)
    except UsageError as exc:
        print(usage_line(exc), file=sys.stderr)
        return 2
    flags = [arg for arg in unknown if arg.startswith("-")]
    if flags:
        return refuse_unknown_flags(parser, args.command, flags)
    if unknown:  # argparse gives a command's trailing list only the items before its first flag: the rest too
        trailing = getattr(args, "overrides", None)
        if trailing is None:
            return refuse_unknown_flags(parser, args.command, unknown)
        trailing.extend(unknown)
    try:
        return int(args._run(args) or 0)
    except NavpipeError as exc:
        print(f"navpipe {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"navpipe {args.command}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
