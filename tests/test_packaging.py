"""A pip-installed navpipe works from any directory: the wheel holds the shipped configs and models, and a
``--config``/``--checkpoint`` that does not exist where navpipe runs names a shipped one (pipeline/shipped.py)."""

from __future__ import annotations

import glob
import os
import tomllib
from pathlib import Path

import pytest
from setuptools import find_namespace_packages

from pipeline.cli import main
from pipeline.config import read_yaml_mapping
from pipeline.shipped import find_shipped, local_or_shipped, shipped_names, shipped_root

ROOT = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _one_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"navpipe {argv[0]}: error: "), lines
    return lines[0]


# ------------------------------------------------------------------------------------------------ the wheel
def test_the_package_list_is_every_package_plus_the_mapped_folders():
    """pyproject.toml lists packages by hand (a find directive cannot add a mapped folder): a new subpackage of
    pipeline/ or probes/ missing from that list would be left out of the wheel."""
    found = set(find_namespace_packages(where=str(ROOT), include=["pipeline*", "probes*"]))
    mapped = set(SETUPTOOLS["package-dir"])
    assert mapped == {"pipeline.data.configs", "pipeline.data.models"}
    assert set(SETUPTOOLS["packages"]) == found | mapped


@pytest.mark.parametrize("kind", ["configs", "models"])
def test_the_package_data_globs_cover_every_shipped_file(kind):
    """The globs, read as setuptools' build_py reads them (glob.glob, recursive), match every file of the folder."""
    package = f"pipeline.data.{kind}"
    folder = ROOT / SETUPTOOLS["package-dir"][package]
    assert folder == ROOT / kind
    matched = {
        Path(f)
        for pattern in SETUPTOOLS["package-data"][package]
        for f in glob.glob(os.path.join(folder, pattern), recursive=True)
    }
    every = {p for p in folder.rglob("*") if p.is_file()}
    assert every and matched == every, sorted(str(p.relative_to(ROOT)) for p in every - matched)


# ------------------------------------------------------------------------------------------------ the resolver
def test_outside_the_checkout_the_shipped_folders_are_the_repositorys():
    assert shipped_root("configs") == ROOT / "configs" and shipped_root("models") == ROOT / "models"
    assert "train/demo" in shipped_names("configs") and "imagenav" in shipped_names("models")


@pytest.mark.parametrize(
    ("given", "kind", "shipped"),
    [
        ("imagenav", "models", "models/imagenav"),
        ("models/imagenav", "models", "models/imagenav"),
        ("models/icemaze/model.safetensors", "models", "models/icemaze/model.safetensors"),
        ("train/demo", "configs", "configs/train/demo.yaml"),
        ("train/demo.yaml", "configs", "configs/train/demo.yaml"),
        ("configs/train/demo.yaml", "configs", "configs/train/demo.yaml"),
    ],
)
def test_a_shipped_name_resolves_from_any_directory(monkeypatch, tmp_path, given, kind, shipped):
    monkeypatch.chdir(tmp_path)
    assert local_or_shipped(given, kind) == ROOT / shipped


@pytest.mark.parametrize("given", ["nosuch", "models", "../models/imagenav", str(ROOT / "models" / "nosuch")])
def test_what_names_no_shipped_model_stays_as_given(monkeypatch, tmp_path, given):
    monkeypatch.chdir(tmp_path)
    assert find_shipped(given, "models") is None and local_or_shipped(given, "models") == Path(given)


def test_an_existing_local_path_wins(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs" / "train").mkdir(parents=True)
    (tmp_path / "configs" / "train" / "demo.yaml").write_text("iterations: 3\n")
    (tmp_path / "imagenav").mkdir()
    assert local_or_shipped("configs/train/demo.yaml", "configs") == Path("configs/train/demo.yaml")
    assert read_yaml_mapping("configs/train/demo.yaml") == {"iterations": 3}
    assert local_or_shipped("imagenav", "models") == Path("imagenav")


def test_an_unknown_checkpoint_is_one_line_listing_the_shipped_models(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    err = _one_error(capsys, ["eval", "--checkpoint", "imagenv", "--episodes", "2"])
    assert "imagenv does not exist" in err and "shipped models: icemaze, imagenav, " in err, err


def test_an_unknown_config_is_one_line_listing_the_shipped_configs(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    err = _one_error(capsys, ["train", "--config", "train/nosuch", "--run", str(tmp_path / "r")])
    assert "config file train/nosuch does not exist" in err and "train/demo" in err and "probe/smoke" in err, err
    assert not (tmp_path / "r").exists()


def test_eval_of_a_shipped_model_runs_from_an_empty_directory(capsys, monkeypatch, tmp_path):
    """What `navpipe eval --checkpoint imagenav` does after `pip install navpipe`, in a folder with nothing in it."""
    work = tmp_path / "empty"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["eval", "--checkpoint", "imagenav", "--episodes", "2", "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e").is_dir() and any((tmp_path / "e").iterdir())
    assert sorted(p.name for p in work.iterdir()) == [], "eval wrote into the working directory"
