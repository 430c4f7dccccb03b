"""A whole ``navpipe probe`` job (:func:`run_probes`): the rows asked for, probed on one probe set, reported."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.checkpoints.run_folder import check_owner, run_lock
from pipeline.config import ConfigError, save_config
from probes.config import ProbeJobConfig
from probes.dataset import (
    ProbeDataset,
    ensure_probe_dataset,
)
from probes.linear import ProbeResult, linear_probe, mean_over_trials
from probes.report import ProbeRow, pick_baseline, table_markdown, write_probe_report
from probes.supervised import supervised_reference

DEFAULT_ENCODER = {"name": "small_cnn", "image_size": 64}  # the CPU default encoder (docs/ARCHITECTURE.md section 5)
STAGE = "probe"  # the owner its --out folder records (pipeline/checkpoints/run_folder.py)


@dataclass(frozen=True)
class RowRequest:
    """One row to compute: ``kind`` random-init / checkpoint / supervised, and a checkpoint path for the latter."""

    kind: str
    checkpoint: str = ""
    name: str = ""


def checkpoint_request(arg: str) -> RowRequest:
    """``PATH`` or ``NAME=PATH`` (a name for the table row); the default name is ``<run>/<ckpt>``."""
    name, path = "", arg
    if "=" in arg and not Path(arg).exists():
        name, path = arg.split("=", 1)
    return RowRequest("checkpoint", path, name)


def _checkpoint_row_name(path: str) -> str:
    from pipeline.checkpoints.folders import resolve_checkpoint

    folder = resolve_checkpoint(path)
    return f"{folder.parent.parent.name}/{folder.name}" if folder.parent.name == "checkpoints" else folder.name


def _load_checkpoints(requests: list[RowRequest], expect: str | None) -> dict[str, tuple]:
    """Encoders of every checkpoint row, loaded up front so a bad checkpoint fails before any training."""
    from pipeline.checkpoints.files import load_encoder

    return {r.checkpoint: load_encoder(r.checkpoint, expect=expect) for r in requests if r.kind == "checkpoint"}


def _check_sizes(cfg: ProbeJobConfig, loaded: dict[str, tuple]) -> None:
    """Refuse, before a view is rendered, a checkpoint whose encoder reads another image size than the probe
    set's: its features would be of images it never saw at that size, or it would fail halfway."""
    for path, (_, spec) in loaded.items():
        size = spec.get("image_size")
        if size is not None and int(size) != cfg.data.resolution:
            raise ConfigError(
                f"checkpoint {path} reads {size} px views but data.resolution={cfg.data.resolution}; set "
                f"data.resolution={size} (a probe set of that size) or probe a {cfg.data.resolution} px checkpoint"
            )


def _built_spec(cfg: ProbeJobConfig, loaded: dict[str, tuple]) -> dict:
    """Architecture of the random-init and supervised rows: the config's, else the first checkpoint's. A built
    encoder reads the probe set's views, so its input size is ``data.resolution``."""
    if cfg.encoder is not None:
        return {"name": cfg.encoder, "image_size": cfg.data.resolution}
    if loaded:
        return dict(next(iter(loaded.values()))[1])
    return {**DEFAULT_ENCODER, "image_size": cfg.data.resolution}


def _probe_row(
    request: RowRequest, cfg: ProbeJobConfig, data: ProbeDataset, loaded: dict, spec: dict, progress: bool
) -> ProbeRow:
    from pipeline.models import build_encoder

    pc = cfg.probe
    if request.kind == "supervised":
        name = request.name
        result, trials = mean_over_trials(
            lambda s: supervised_reference(spec, data, pc, desc=name, progress=progress, seed=s), pc
        )
        return ProbeRow(name, "supervised", "", spec, result, [_trial(r) for r in trials])
    if request.kind == "random-init":
        import torch

        name = request.name
        kwargs = {k: v for k, v in spec.items() if k not in ("name", "image_size")}

        def run(seed: int) -> ProbeResult:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                encoder = build_encoder(spec["name"], image_size=spec["image_size"], **kwargs)
            return linear_probe(encoder, data, pc, desc=name, progress=progress, seed=seed)

        result, trials = mean_over_trials(run, pc)
        return ProbeRow(name, "random-init", "", spec, result, [_trial(r) for r in trials])
    encoder, ckpt_spec = loaded[request.checkpoint]
    name = request.name
    result, trials = mean_over_trials(
        lambda s: linear_probe(encoder, data, pc, desc=name, progress=progress, seed=s), pc
    )
    return ProbeRow(name, "checkpoint", str(request.checkpoint), ckpt_spec, result, [_trial(r) for r in trials])


DEFAULT_NAMES = {"random-init": "randomly initialised", "supervised": "supervised (end to end)"}


def named(requests: list[RowRequest]) -> list[RowRequest]:
    """Fill in default row names, in the paper's order (random init, trained agents, reference), all distinct."""
    order = {"random-init": 0, "checkpoint": 1, "supervised": 2}
    out = []
    for r in sorted(requests, key=lambda r: order[r.kind]):
        default = DEFAULT_NAMES.get(r.kind) or _checkpoint_row_name(r.checkpoint)
        out.append(RowRequest(r.kind, r.checkpoint, r.name or default))
    names = [r.name for r in out]
    if len(names) != len(set(names)):
        raise ConfigError(f"row names must be distinct, got {names}; name checkpoint rows with NAME=PATH")
    return out


def _trial(result: ProbeResult) -> dict[str, float]:
    return {"top1": result.top1, "top5": result.top5, "best_epoch": result.best_epoch}


def run_probes(
    cfg: ProbeJobConfig,
    requests: list[RowRequest],
    data_must_match: bool = False,
    progress: bool = True,
) -> tuple[list[ProbeRow], dict[str, Path], str]:
    """Build or load the probe set, probe every requested row, write the report; returns rows, paths, table."""
    if not requests:
        raise ConfigError("nothing to probe: pass --checkpoint PATH (repeatable), --random-init and/or --supervised")
    requests = named(requests)
    if cfg.baseline is not None and not any(cfg.baseline in (r.name, r.kind) for r in requests):
        raise ConfigError(f"baseline={cfg.baseline!r} is not one of the rows {[r.name for r in requests]}")
    out = Path(cfg.out)
    check_owner(out, STAGE)  # a folder another stage owns is refused before the probe set is built
    loaded = _load_checkpoints(requests, cfg.encoder)
    _check_sizes(cfg, loaded)
    spec = _built_spec(cfg, loaded)
    data = ensure_probe_dataset(cfg.data, must_match=data_must_match, progress=progress)
    with run_lock(out, STAGE):  # the report folder is probe's: its config.yaml is never another run's
        save_config(cfg, out / "config.yaml")
        start = time.perf_counter()
        rows = [_probe_row(r, cfg, data, loaded, spec, progress) for r in requests]
        baseline = pick_baseline(rows, cfg.baseline)
        extra = {"seconds": time.perf_counter() - start, "dataset": str(data.root)}
        paths = write_probe_report(out, rows, baseline, data.meta, extra)
        log_tensorboard(out, rows)
    return rows, paths, table_markdown(rows, baseline, data.meta)


def log_tensorboard(out: Path, rows: list[ProbeRow]) -> None:
    """Each row's training curve as TensorBoard events under ``out/tb/<row>``, keyed by epoch (the probe's own
    clock, the same for every row), beside train's and relpose's events; report.json keeps the same numbers."""
    from pipeline.checkpoints.run_folder import tensorboard
    from pipeline.filenames import slug

    for row in rows:
        writer = tensorboard(out, f"tb/{slug(row.name)}")
        if writer is None:
            return
        for record in row.result.history:
            for key, value in record.items():
                if key != "epoch":
                    writer.add_scalar(f"probe/{key}", value, int(record["epoch"]))
        writer.close()
