"""The ``--help`` text of the Hydra commands: each command lists the config groups it takes.

Hydra's ``$APP_CONFIG_GROUPS`` lists every group of the config folder, also those a command does not
compose (``t4m-eval`` takes no ``model/``); the commands' ``hydra.help.template`` lists their own with the
``${t4m_groups:GROUP,...}`` resolver registered here.
"""

from __future__ import annotations

from hydra.core.global_hydra import GlobalHydra
from hydra.core.object_type import ObjectType
from omegaconf import OmegaConf

__all__ = ["GROUPS_RESOLVER", "format_groups", "register_help_resolver"]

GROUPS_RESOLVER = "t4m_groups"


def format_groups(*groups: str) -> str:
    """One ``group: option, option, ...`` line per config group, in the order given; a group without
    options is left out. Options come from Hydra's whole search path, so a user's ``--config-dir`` or
    ``hydra.searchpath`` folder shows its own beside the packaged ones. Files whose name starts with ``_``
    (a group's shared ``_base``, which its options extend) are not listed."""
    loader = GlobalHydra.instance().config_loader()
    lines = []
    for group in groups:
        found = loader.get_group_options(group, results_filter=ObjectType.CONFIG)
        options = [option for option in found if not option.startswith("_")]
        if options:
            lines.append(f"{group}: {', '.join(options)}")
    return "\n".join(lines)


def register_help_resolver() -> None:
    """Register ``${t4m_groups:data,trainer}`` (:func:`format_groups`) for the help templates."""
    if not OmegaConf.has_resolver(GROUPS_RESOLVER):
        OmegaConf.register_new_resolver(GROUPS_RESOLVER, lambda *groups: format_groups(*map(str, groups)))
