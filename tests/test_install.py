"""A wheel of the committed tree works where no checkout is: configs packaged, commands run in any folder.

The wheel is built from a fresh ``git clone`` of HEAD (uncommitted changes are not in it) and installed,
not editable, into a new virtual environment. That environment sees the running one's site-packages for
the dependencies (torch, lightning, ...) but not their ``.pth`` files, so the editable checkout stays out
of it and ``import t4m`` finds only the wheel. Nothing is downloaded.
"""

from __future__ import annotations

import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from tests.conftest import tiny_overrides

REPO = Path(__file__).resolve().parents[1]
BIN = "Scripts" if os.name == "nt" else "bin"

# A user's own config folder: a data option built on a packaged one, and an experiment that selects it.
USER_DATA = """\
defaults:
  - synthetic_tiny
  - _self_
batch_size: 3
"""
USER_EXPERIMENT = """\
# @package _global_
defaults:
  - override /data: tiny_local
seed: 4321
"""


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> str:
    """Run ``cmd``; its stdout, or a failure that shows both streams."""
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Clone, build, install into a new venv; the venv, the wheel, a folder outside any checkout, its env."""
    root = tmp_path_factory.mktemp("install")
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "T4M_CONFIG_DIR"}}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    clone, dist, venv, work = root / "clone", root / "dist", root / "venv", root / "work"
    work.mkdir()
    _run(["git", "clone", "--quiet", str(REPO), str(clone)], root, env)
    pip = [sys.executable, "-m", "pip"]
    _run(
        [*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index", "-w", str(dist), str(clone)],
        root,
        env,
    )
    (wheel,) = dist.glob("t4m-*.whl")
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], root, env)
    python = venv / BIN / "python"
    _run([*pip, "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)], root, env)
    # the dependencies from this environment: plain path lines, so that its .pth files (the editable
    # install among them) are not processed
    purelib = _run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], work, env
    )
    (Path(purelib.strip()) / "_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    user = root / "my_conf"
    (user / "data").mkdir(parents=True)
    (user / "experiment").mkdir()
    (user / "data" / "tiny_local.yaml").write_text(USER_DATA)
    (user / "experiment" / "mine.yaml").write_text(USER_EXPERIMENT)
    return {
        "venv": venv,
        "wheel": wheel,
        "clone": clone,
        "work": work,
        "user": user,
        "env": env,
        "root": root,
    }


def test_wheel_ships_every_config(install: dict) -> None:
    conf = install["clone"] / "src" / "t4m" / "conf"
    committed = {f"t4m/conf/{p.relative_to(conf).as_posix()}" for p in conf.rglob("*.yaml")}
    shipped = {n for n in zipfile.ZipFile(install["wheel"]).namelist() if n.startswith("t4m/conf/")}
    assert {"t4m/conf/model/encoder/mit_b0.yaml", "t4m/conf/row/table1/trans4map.yaml"} <= committed
    assert "t4m/conf/hydra/launcher/slurm.yaml" in committed
    assert shipped == committed


def test_venv_imports_the_wheel(install: dict) -> None:
    """``t4m`` in the new venv is the wheel's (located, not imported: the commands below import it)."""
    code = "import importlib.util, sys; print(importlib.util.find_spec('t4m').origin); print(sys.path)"
    out = _run([str(install["venv"] / BIN / "python"), "-c", code], install["work"], install["env"])
    origin, path = out.splitlines()
    assert Path(origin).resolve().is_relative_to(install["venv"].resolve())
    assert str(REPO / "src") not in path  # the editable checkout is not on the path


def test_cfg_job_composes_with_a_user_config_dir(install: dict) -> None:
    train = str(install["venv"] / BIN / "t4m-train")
    cmd = [train, "--config-dir", str(install["user"]), "experiment=mine", "--cfg", "job"]
    cfg = yaml.safe_load(_run(cmd, install["work"], install["env"]))
    assert cfg["task_name"] == "train" and cfg["seed"] == 4321
    assert cfg["data"]["batch_size"] == 3  # the user's option ...
    assert cfg["data"]["_target_"].endswith("SyntheticWorldDataModule")  # ... on the packaged one
    assert cfg["model"]["encoder"]["backbone"] == "mit_b0"


def test_fast_dev_run_with_a_user_search_path(install: dict, tiny_world: Path) -> None:
    out = install["root"] / "run"
    overrides = [
        *tiny_overrides(tiny_world, out),
        f"hydra.searchpath=[file://{install['user']}]",
        "data=tiny_local",
        f"paths.data_dir={install['root'] / 'data'}",
    ]
    _run([str(install["venv"] / BIN / "t4m-train"), *overrides], install["work"], install["env"])
    assert (out / "metrics.json").is_file()
    assert not any(install["work"].iterdir())  # nothing written to the working folder


def test_eval_help(install: dict) -> None:
    text = _run([str(install["venv"] / BIN / "t4m-eval"), "--help"], install["work"], install["env"])
    assert "ckpt_path" in text and "data: " in text
