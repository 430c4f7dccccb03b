"""``navpipe report``: the report of a real tiny training run, its tables against the run's own files,
its figures, the fallbacks (no evaluations, no probes) and clean errors for folders that are not runs.

One tiny ImageNav run (one iteration of four 12-step episodes, stored as LeRobot and MCAP, two evaluation
episodes) with a tiny probe job on it, and one tiny IceMaze run, are built once per session by :func:`tiny_data`
and :func:`tiny_icemaze_run`; tests/test_notebooks.py reuses them. Building them takes about two minutes on 2 busy
cores, the reports about 20 s.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import NavpipeError
from pipeline.report import learning_curves, load_run, read_logs

TRAIN = [
    "iterations=1",
    "episodes_per_iteration=4",
    "actors=1",
    "envs_per_actor=2",
    "model.hidden_size=32",
    "eval_episodes=2",
    "env_config.max_steps=12",
    "env_config.difficulty=easy",
    "env_config.layout={max_rooms: 3}",
    "formats=[lerobot, mcap]",  # notebook 01 opens the run's dataset with LeRobot as well as MCAP
]
ICEMAZE_TRAIN = [
    "env=icemaze",
    "reward=min_distance",
    "iterations=1",
    "episodes_per_iteration=4",
    "actors=1",
    "envs_per_actor=2",
    "model.hidden_size=32",
    "eval_episodes=2",
    "env_config.max_steps=10",
]
PROBE = [
    "--random-init",
    "--epochs",
    "2",
    "--no-progress",
    "data.train_images=120",
    "data.val_images=60",
    "data.num_train_scenes=4",
    "data.num_test_scenes=2",
]


def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trained run with an evaluation and probe results in ``<run>/probe``, built once per test session."""
    run = tmp_path_factory.getbasetemp() / "tiny-report-data" / "tiny"
    if not (run / "probe" / "results.json").is_file():
        shutil.rmtree(run.parent, ignore_errors=True)
        assert main(["train", "--quiet", "--run", str(run), *TRAIN]) == 0
        probe_data = str(run.parent / "probe-data")
        assert main(["probe", "--checkpoint", str(run), "--data", probe_data, "--out", str(run / "probe"), *PROBE]) == 0
    return run


def tiny_icemaze_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-iteration IceMaze run of 10-step episodes with a 2-episode evaluation (~30 s), once per session."""
    run = tmp_path_factory.getbasetemp() / "tiny-report-data" / "ice"
    if not (run / "eval").is_dir():
        shutil.rmtree(run, ignore_errors=True)
        assert main(["train", "--quiet", "--run", str(run), *ICEMAZE_TRAIN]) == 0
    return run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tiny_data(tmp_path_factory)


@pytest.fixture(scope="module")
def report_dir(run_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert main(["report", str(run_dir), "--icemaze", "--out", str(out)]) == 0
    return out


def _assert_picture(path: Path, min_side: int = 200) -> None:
    """A PNG that was really drawn: big enough, and not one flat colour."""
    image = matplotlib.image.imread(path)
    assert min(image.shape[:2]) >= min_side, f"{path.name} is only {image.shape[:2]}"
    assert float(np.std(image[..., :3])) > 0.02, f"{path.name} is blank"


def _section(text: str, title: str) -> str:
    start = text.index(title)
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else None]


def test_report_tables_hold_the_runs_numbers(run_dir, report_dir):
    text = (report_dir / "report.md").read_text()
    logs = read_logs(run_dir / "logs.jsonl")
    evals = sorted((run_dir / "eval").glob("v*/results.json"))
    summary = json.loads(evals[-1].read_text())["summary"]

    table1 = _section(text, "## Navigation performance")
    row = next(line for line in table1.splitlines() if line.startswith(f"| {run_dir.name} | "))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    expected = []
    for d in ("easy", "medium", "hard", "overall"):
        for metric in ("sr", "spl"):
            value, low, high = (summary.get(f"{metric}{part}/{d}") for part in ("", "_low", "_high"))
            expected.append("-" if value is None else f"{value:.2f} ({low:.2f}-{high:.2f})")
    assert cells == expected
    assert f"| {logs[-1]['frames_total']:,} |" in table1, "the runs table gives the frames the log reached"
    assert f"v{logs[-1]['version']}, 2 test episodes" in table1

    probes = json.loads((run_dir / "probe" / "results.json").read_text())
    table2 = _section(text, "## Visual representations")
    for probe_row in probes["rows"]:
        r = probe_row["result"]
        assert f"| {probe_row['name']} | small_cnn | {100 * r['top5']:.1f} | {100 * r['top1']:.1f} |" in table2
    assert "baseline |" in table2

    assert "Sources: tiny: evaluations" in text
    assert "## IceMaze: both hallway layouts" in text and "| adaptive (turns back when stuck) | right | goal |" in text


def test_report_figures_exist_and_are_drawn(report_dir):
    text = (report_dir / "report.md").read_text()
    linked = [line.split("](", 1)[1].rstrip(")") for line in text.splitlines() if line.startswith("![")]
    pngs = sorted(p.relative_to(report_dir).as_posix() for p in report_dir.rglob("*.png"))
    assert sorted(linked) == pngs, "every figure is linked from the markdown, and every link has its figure"
    names = " ".join(pngs)
    assert "learning_curves.png" in names and "icemaze_paths.png" in names
    assert len([p for p in pngs if p.startswith("episode_")]) == 2, "both evaluation episodes are drawn"
    assert len([p for p in pngs if p.startswith("probes/")]) == 2, "a confusion matrix per probe row"
    for png in pngs:
        _assert_picture(report_dir / png)


def test_run_without_evaluations_or_probes_falls_back(run_dir, tmp_path):
    """A run still training: no eval folder, no probes, eval keys not yet logged, a half-written last log line."""
    copy = tmp_path / "early"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns("eval", "probe", "tb"))
    lines = [
        {k: v for k, v in json.loads(x).items() if not k.startswith("eval/")} for x in (copy / "logs.jsonl").open()
    ]
    (copy / "logs.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines) + '{"iteration": 1, "vers')

    run = load_run(copy)
    assert len(run.logs) == len(lines) and run.latest_eval is None
    assert {c.source for c in learning_curves(run).values()} == {"train"}
    out = tmp_path / "report"
    assert main(["report", str(copy), "--episodes", "1", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "No probe results in this run" in text
    assert "No run has an evaluation yet" in text
    assert "early: training episodes" in text
    assert "training episodes of policy v0 (the run has no evaluation dataset)" in text
    assert len(list(out.glob("episode_*.png"))) == 1


@pytest.mark.parametrize(
    "target, message",
    [
        ("missing", "does not exist"),
        ("empty", "is not a training run"),
        ("run/dataset", "is a dataset, not a training run"),
        ("run/checkpoints/ckpt_000001", "is a checkpoint, not a training run"),
        ("run/probe", "holds evaluation or probe results"),
        ("run/config.yaml", "is a file, not a run folder"),
    ],
)
def test_folders_that_are_not_runs_get_clear_errors(run_dir, tmp_path, capsys, target, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "run").symlink_to(run_dir)
    assert main(["report", str(tmp_path / target), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "navpipe report: error:" in err and message in err and "Traceback" not in err


def test_bad_probes_folder_and_empty_log(run_dir, tmp_path, capsys):
    assert main(["report", str(run_dir), "--probes", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "--probes" in capsys.readouterr().err
    (tmp_path / "fresh").mkdir()
    shutil.copy(run_dir / "config.yaml", tmp_path / "fresh" / "config.yaml")
    (tmp_path / "fresh" / "logs.jsonl").write_text("")
    with pytest.raises(NavpipeError, match="has not logged an iteration yet"):
        load_run(tmp_path / "fresh")


def test_icemaze_run_gets_its_own_section(run_dir, tmp_path_factory, tmp_path):
    """An IceMaze run is kept out of Table 1 and Figure 6; its SR by layout and its stored paths are shown."""
    ice = tiny_icemaze_run(tmp_path_factory)
    summary = json.loads(next((ice / "eval").glob("v*/results.json")).read_text())["summary"]
    out = tmp_path / "report"
    assert main(["report", str(run_dir), str(ice), "--episodes", "1", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "| ice |" not in _section(text, "## Navigation performance")
    icemaze = _section(text, "## IceMaze")
    row = next(line for line in icemaze.splitlines() if line.startswith("| ice | min_distance |"))
    overall = f"{summary['sr/overall']:.2f}"
    assert f"| {overall} | {summary['episode_length']:.1f} |" in row
    assert "| ice (evaluation of checkpoint v1) |" in icemaze and "scripted" not in icemaze
    for png in ("icemaze_curves.png", "icemaze_paths.png"):
        _assert_picture(out / png)


def test_results_table_columns_follow_the_env():
    from pipeline.metrics import table1_markdown

    imagenav = table1_markdown({"a": {"sr/easy": 0.5, "spl/easy": 0.25, "sr/overall": 0.5, "spl/overall": 0.25}})
    assert imagenav.splitlines()[0].startswith("| run | EASY SR | EASY SPL | MEDIUM SR")
    assert imagenav.splitlines()[2] == "| a | 0.50 | 0.25 | - | - | - | - | 0.50 | 0.25 |"
    icemaze = table1_markdown({"b": {"sr/icy_left": 0.1, "spl/icy_left": 0.0, "sr/overall": 0.05, "spl/overall": 0}})
    assert icemaze.splitlines()[0] == "| run | ICY_LEFT SR | ICY_LEFT SPL | OVERALL SR | OVERALL SPL |"
    assert icemaze.splitlines()[2] == "| b | 0.10 | 0.00 | 0.05 | 0.00 |"


def test_a_relpose_run_gets_its_own_table_and_curve(tmp_path):
    from pipeline.report import write_report

    run = tmp_path / "relpose_corr"
    run.mkdir()
    (run / "config.yaml").write_text("env: imagenav\nfusion: correlation\n")
    figures = {
        "relpose/bearing_median_deg": 30.0, "relpose/shuffled_bearing_median_deg": 60.0,
        "relpose/constant_bearing_median_deg": 88.0, "relpose/bearing_within20": 0.4, "relpose/bearing_within45": 0.7,
        "relpose/distance_median_m": 0.3, "relpose/constant_distance_median_m": 0.4,
        "relpose/near_distance_median_m": 0.2, "relpose/yaw_median_deg": 20.0,
    }  # fmt: skip
    lines = [{"step": s, "pairs_seen": 1000 * s, "wall_s": 60.0 * s, "pairs_per_s": 16.7, **figures} for s in (0, 5)]
    (run / "logs.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    report = write_report([run], tmp_path / "out").read_text()
    assert "## Relative pose from two panoramas" in report and "## Learning curves" not in report
    assert "| relpose_corr | correlation | 5,000 | 17 | 5 | 30.0 | 60.0 | 88.0 |" in report
    assert (tmp_path / "out" / "relpose_curves.png").stat().st_size > 1000


def test_a_relpose_agent_run_gets_a_row_per_checkpoint_and_no_training_curves(tmp_path):
    from pipeline.report import write_report

    run = tmp_path / "agent"
    run.mkdir()
    (run / "config.yaml").write_text("env: imagenav\nestimator: models/imagenav_relpose\n")
    lines = [
        {"version": 0, "steps": 1000, "loss": 0.6, "agent/val_accuracy": 0.7, "agent/val_nll": 0.61,
         "dagger/beta": 1.0, "wall_s": 120.0},
        {"version": 1, "steps": 1200, "loss": 0.5, "agent/val_accuracy": 0.74, "agent/val_nll": 0.59,
         "dagger/beta": 0.5, "dagger/played_steps": 200, "wall_s": 240.0},
    ]  # fmt: skip
    (run / "logs.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    report = write_report([run], tmp_path / "out").read_text()
    assert "## A policy over a frozen relative-pose network" in report and "## Learning curves" not in report
    assert "| agent | BC | 1,000 | 1 | 0.700 | 0.610 | 2 |" in report
    assert "| agent | DAgger 1 | 1,200 | 0.5 | 0.740 | 0.590 | 4 |" in report


def test_the_report_names_runs_and_probe_results_relative_to_itself(tmp_path):
    """The report and the runs beside it can be moved together: no path in it is absolute."""
    from pipeline.report import write_report

    run = tmp_path / "work" / "runs" / "relpose_corr"
    (run / "probe").mkdir(parents=True)
    (run / "config.yaml").write_text("env: imagenav\nfusion: correlation\n")
    (run / "logs.jsonl").write_text(json.dumps({"step": 0, "pairs_seen": 0, "wall_s": 1.0}) + "\n")
    row = {"name": "random_init", "encoder": {"name": "small_cnn"}, "result": {"top1": 0.2, "top5": 0.6}}
    (run / "probe" / "results.json").write_text(json.dumps({"rows": [row], "classes": ["kitchen", "bedroom"]}))
    out = tmp_path / "work" / "outputs" / "report"
    write_report([run], out)
    moved = tmp_path / "moved"
    shutil.move(tmp_path / "work", moved)
    text = (moved / "outputs" / "report" / "report.md").read_text()
    assert str(tmp_path) not in text
    assert "`relpose_corr` (../../runs/relpose_corr)" in text
    assert "From `../../runs/relpose_corr/probe/results.json`:" in text
    assert (moved / "outputs" / "report" / "../../runs/relpose_corr/probe/results.json").is_file()
