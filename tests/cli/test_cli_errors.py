"""The Hydra commands' one-line errors, their --help, and the run folder a failed t4m-train leaves."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hydra.core.config_store import ConfigStore
from hydra.core.plugins import Plugins
from hydra.errors import MissingConfigException

from t4m.cli import evaluate, train
from t4m.cli.errors import UsageError, describe


def _run(main, argv: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of an entry point's ``main()`` with ``argv``."""
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    try:
        main()
        status = 0
    except SystemExit as stop:
        status = int(stop.code or 0)
    out, err = capsys.readouterr()
    return status, out, err


def test_eval_without_ckpt_path_says_so_in_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    argv = ["t4m-eval", f"hydra.run.dir={tmp_path / 'run'}"]
    status, _, err = _run(evaluate.main, argv, monkeypatch, capsys)
    assert status == 2
    assert err == f"{evaluate.MISSING_CKPT}\n"


def test_full_error_shows_the_exception(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(sys, "argv", ["t4m-eval", f"hydra.run.dir={tmp_path / 'run'}"])
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(UsageError, match="needs ckpt_path"):
        evaluate.main()


def test_launcher_without_submitit_names_the_extra(tmp_path: Path, monkeypatch, capsys) -> None:
    Plugins.instance()  # registers the installed launchers' configs; then the slurm one is taken away
    monkeypatch.delitem(ConfigStore.instance().repo["hydra"]["launcher"], "submitit_slurm.yaml")
    argv = ["t4m-train", "-m", "hydra/launcher=slurm", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    status, _, err = _run(train.main, argv, monkeypatch, capsys)
    assert status == 2 and err.count("\n") == 1
    assert "pip install hydra-submitit-launcher" in err and 'pip install -e ".[slurm]"' in err


def test_describe_keeps_hydra_messages_on_one_line() -> None:
    error = MissingConfigException(
        "In 'train': Could not find 'data/nope'\n\nAvailable options in 'data':\n\tmp3d\n\tsynthetic_tiny\n"
        "Config search path:\n\tprovider=hydra, path=pkg://hydra.conf",
        missing_cfg_file="data/nope",
    )
    message, status = describe("t4m-train", error)
    assert status == 2 and "\n" not in message and "search path" not in message
    assert message == (
        "t4m-train: error: In 'train': Could not find 'data/nope' Available options in 'data': "
        "mp3d, synthetic_tiny"
    )
    assert describe("t4m-eval", FileNotFoundError("no file x")) == ("t4m-eval: error: no file x", 1)


def test_eval_help_lists_only_its_groups(monkeypatch, capsys) -> None:
    status, out, _ = _run(evaluate.main, ["t4m-eval", "--help"], monkeypatch, capsys)
    assert status == 0 and out.startswith("t4m-eval: evaluate a t4m checkpoint")
    groups = out.split("== Config groups (group=option) ==")[1].split("==")[0]
    assert (
        "data: mp3d, mp3d_fixture, replica, synthetic_narrow, synthetic_pano, synthetic_paper, synthetic_tiny"
        in groups
    )
    assert "trainer:" in groups
    assert "model" not in groups and "callbacks" not in groups and "logger" not in groups
    assert "Powered by Hydra" not in out


def test_train_help_lists_its_groups(monkeypatch, capsys) -> None:
    status, out, _ = _run(train.main, ["t4m-train", "--help"], monkeypatch, capsys)
    assert status == 0 and out.startswith("t4m-train: train a mapper")
    groups = out.split("== Config groups (group=option) ==")[1].split("==")[0]
    for group in ("data:", "model:", "model/encoder:", "model/memory:", "model/decoder:", "hydra/launcher:"):
        assert f"\n{group} " in groups, group
    encoders = next(line for line in groups.splitlines() if line.startswith("model/encoder: "))
    assert "mit_b0" in encoders and "_base" not in encoders  # a group's shared base is no option to list


def test_train_help_lists_the_options_of_a_user_config_dir(tmp_path: Path, monkeypatch, capsys) -> None:
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "my_run.yaml").write_text("# @package _global_\nseed: 1\n")
    argv = ["t4m-train", "--config-dir", str(tmp_path), "--help"]
    status, out, _ = _run(train.main, argv, monkeypatch, capsys)
    experiments = next(line for line in out.splitlines() if line.startswith("experiment: "))
    options = experiments.removeprefix("experiment: ").split(", ")
    assert status == 0 and "my_run" in options and "table1_mp3d" in options


FAIL_IN_SETUP = "model.class_balance=-1"
"""An override that makes t4m-train fail after Hydra made the run folder (the task refuses it)."""


def test_failed_train_removes_its_empty_run_folder(tmp_path: Path, monkeypatch, capsys) -> None:
    run = tmp_path / "run"
    argv = ["t4m-train", FAIL_IN_SETUP, f"hydra.run.dir={run}", f"paths.data_dir={tmp_path}"]
    status, _, err = _run(train.main, argv, monkeypatch, capsys)
    assert status == 1 and err.count("\n") == 1 and "model.class_balance must be >= 0" in err
    assert not run.exists()


@pytest.mark.parametrize("keep", ["checkpoints", "resume"])
def test_failed_train_keeps_a_folder_with_more_or_a_resume_target(
    keep: str, tmp_path: Path, monkeypatch, capsys
) -> None:
    run = tmp_path / "run"
    argv = ["t4m-train", FAIL_IN_SETUP, f"hydra.run.dir={run}", f"paths.data_dir={tmp_path}"]
    if keep == "checkpoints":
        (run / "checkpoints").mkdir(parents=True)
        (run / "checkpoints" / "epoch_0.ckpt").write_bytes(b"weights")
    else:
        argv.append(f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}")  # not there: the run fails
    status, _, _ = _run(train.main, argv, monkeypatch, capsys)
    assert status == 1
    assert (run / ".hydra" / "config.yaml").is_file()
