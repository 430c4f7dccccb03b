"""``navpipe train --resume`` of a finished run says so in one line and writes nothing into the run folder."""

from __future__ import annotations

from pathlib import Path

from test_learner import TINY  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.cli import main


def _files(root: Path) -> dict[str, int]:
    return {p.relative_to(root).as_posix(): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_resuming_a_finished_run_says_it_is_complete_and_writes_nothing(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--quiet", "--run", str(run), "iterations=1", *TINY]) == 0
    before = _files(run)
    capsys.readouterr()
    assert main(["train", "--quiet", "--resume", str(run)]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"run {run} is complete (checkpoint ckpt_000001 of 1 iterations); nothing to do"]
    assert err == ""
    assert _files(run) == before


def test_a_run_whose_last_log_line_a_kill_lost_is_not_complete(tmp_path):
    from pipeline.cli.train import complete_line

    run = tmp_path / "run"
    assert main(["train", "--quiet", "--run", str(run), "iterations=1", *TINY]) == 0
    assert complete_line(run) is not None
    (run / "logs.jsonl").write_text("")  # killed after checkpoint 1, before its log line: resume logs it
    assert complete_line(run) is None
