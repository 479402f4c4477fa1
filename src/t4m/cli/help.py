"""The ``--help`` text of the Hydra commands: each command lists the config groups it takes.

Hydra's ``$APP_CONFIG_GROUPS`` lists every group of the config folder, also those a command does not
compose (``t4m-eval`` takes no ``model/``); the commands' ``hydra.help.template`` lists their own with the
``${t4m_groups:GROUP,...}`` resolver registered here.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from t4m.cli.config import config_dir

__all__ = ["GROUPS_RESOLVER", "format_groups", "register_help_resolver"]

GROUPS_RESOLVER = "t4m_groups"


def format_groups(*groups: str, conf: str | Path | None = None) -> str:
    """One ``group: option, option, ...`` line per config group (folder under ``conf/``), in the order
    given; a group without a folder is left out."""
    folder = Path(conf or config_dir())
    lines = []
    for group in groups:
        options = sorted(path.stem for path in (folder / group).glob("*.yaml"))
        if options:
            lines.append(f"{group}: {', '.join(options)}")
    return "\n".join(lines)


def register_help_resolver() -> None:
    """Register ``${t4m_groups:data,trainer}`` (:func:`format_groups`) for the help templates."""
    if not OmegaConf.has_resolver(GROUPS_RESOLVER):
        OmegaConf.register_new_resolver(GROUPS_RESOLVER, lambda *groups: format_groups(*map(str, groups)))
