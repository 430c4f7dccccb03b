"""Linear probes of visual encoders on rendered room types: the paper's Table 2 (section 5.5, appendix D).

Examples:
  navpipe probe --random-init --supervised
  navpipe probe --checkpoint runs/dense --checkpoint sparse+ssl=runs/sparse-ssl --random-init --supervised
  navpipe probe --config configs/probe/smoke.yaml --random-init --epochs 5 data.train_images=400

Builds the probe set first if ``--data`` (default datasets/imagenav-probe-v1) does not exist. Each row freezes an
encoder (a checkpoint's, or a randomly initialised one) and trains a linear layer on its average-pooled
features; ``--supervised`` trains the same architecture end to end as the upper reference. Writes
``results.json``, ``table.md`` and ``confusion_<row>.png`` to ``--out`` and prints the table. Trailing
``key=value`` overrides set fields of the probe job config (``data.*``, ``probe.*``; see configs/probe/*.yaml), e.g.
``data.renderer=warp`` to render a new probe set with MuJoCo Warp (one launch per scene) instead of GL.
"""

from __future__ import annotations

import argparse

NAME = "probe"
HELP = "linear-probe frozen encoders on rendered room types (Table 2): top-1, top-5, confusion matrices"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="[NAME=]PATH",
        help="a `navpipe train` checkpoint or run folder to probe (repeatable); NAME labels its row",
    )
    parser.add_argument("--random-init", action="store_true", help="add the randomly initialised encoder row")
    parser.add_argument("--supervised", action="store_true", help="add the end-to-end supervised reference row")
    parser.add_argument("--data", help="probe dataset: a name under datasets/ or a path (built if missing)")
    parser.add_argument("--out", help="report folder (default outputs/probe)")
    parser.add_argument("--epochs", type=int, help="training epochs per probe (default 60, appendix D)")
    parser.add_argument("--encoder", help="architecture every row must have (default: the checkpoints' own)")
    parser.add_argument("--baseline", help="row (name, or random-init / supervised) the top-1 gain is against")
    parser.add_argument("--config", help="YAML probe job config, e.g. configs/probe/default.yaml")
    parser.add_argument(
        "--quiet", "--no-progress", dest="quiet", action="store_true", help="no progress bars (--no-progress: the same)"
    )
    parser.add_argument("overrides", nargs="*", help="key=value settings, e.g. probe.patience=5 data.val_images=500")


def config_sections() -> list[tuple[str, str, type]]:
    """The probe job config (data.*, probe.*), for --help."""
    from probes.config import ProbeJobConfig

    return [("Probe job config fields (ProbeJobConfig)", "", ProbeJobConfig)]


def _overrides(args: argparse.Namespace) -> list[str]:
    """The flags given, then the trailing key=value pairs, as overrides of ProbeJobConfig."""
    from pipeline.config import route_overrides
    from probes.config import ProbeJobConfig

    out = []
    if args.data is not None:
        out.append(f"data.name={args.data}")
    for flag, key in (("out", "out"), ("epochs", "probe.epochs"), ("encoder", "encoder"), ("baseline", "baseline")):
        if getattr(args, flag) is not None:
            out.append(f"{key}={getattr(args, flag)}")
    return out + route_overrides(args.overrides, ProbeJobConfig, None)


def _asks_for_data_settings(args: argparse.Namespace) -> bool:
    """Whether the user set how the probe set is built (then an existing set must match those settings)."""
    from pipeline.config import read_yaml_mapping

    from_file = False
    if args.config:
        loaded = read_yaml_mapping(args.config)
        from_file = isinstance(loaded, dict) and bool(set(loaded.get("data") or {}) - {"name", "root"})
    keys = [item.split("=", 1)[0].strip() for item in args.overrides]
    return from_file or any(k.startswith("data.") and k not in ("data.name", "data.root") for k in keys)


def run(args: argparse.Namespace) -> int:
    from pipeline.config import load_config
    from probes.config import ProbeJobConfig

    cfg = load_config(ProbeJobConfig, args.config, _overrides(args))  # checked before torch loads
    from probes import RowRequest, checkpoint_request, run_probes

    requests = [checkpoint_request(c) for c in args.checkpoint]
    if args.random_init:
        requests.append(RowRequest("random-init"))
    if args.supervised:
        requests.append(RowRequest("supervised"))
    rows, paths, table = run_probes(
        cfg, requests, data_must_match=_asks_for_data_settings(args), progress=not args.quiet
    )
    print(table, end="")
    for row in rows:
        r = row.result
        print(f"{row.name}: best epoch {r.best_epoch + 1}/{r.epochs_run}, {r.train_images_per_s:.0f} train images/s")
    print(f"wrote {paths['json']}, {paths['markdown']} and {len(rows)} confusion matrices to {paths['json'].parent}")
    return 0
