"""The repository layout promises of docs/ARCHITECTURE.md section 2."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_datasets_folder_is_not_a_package():
    assert (ROOT / "datasets").is_dir()
    assert not list((ROOT / "datasets").rglob("__init__.py")), "datasets/ must never hold an __init__.py"


def test_import_datasets_gives_hugging_face():
    import datasets

    assert "site-packages" in str(Path(datasets.__file__)), datasets.__file__
    assert hasattr(datasets, "load_dataset")


def test_python_version_file():
    assert (ROOT / ".python-version").read_text().strip() == "3.12"


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    readme = (ROOT / "README.md").read_text()
    assert "make test" in ci and "make test" in readme
