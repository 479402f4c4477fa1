"""A registry of named module classes (timm's ``register_model`` pattern): configs name a part, code never
branches on names, and tests parametrised over :meth:`Registry.names` cover a new entry unasked."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from torch import nn

ModuleT = TypeVar("ModuleT", bound=type[nn.Module])


class Registry:
    """Module classes of one kind (``"memory"``, ``"depth head"``) by name.

    Args:
        kind: what the entries are, for error messages.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.classes: dict[str, type[nn.Module]] = {}

    def register(self, name: str) -> Callable[[ModuleT], ModuleT]:
        """Class decorator adding a class under ``name``.

        Raises:
            ValueError: if ``name`` is already registered.
        """

        def decorator(cls: ModuleT) -> ModuleT:
            if name in self.classes:
                raise ValueError(
                    f"{self.kind} {name!r} is already registered (by {self.classes[name].__qualname__})"
                )
            self.classes[name] = cls
            return cls

        return decorator

    def names(self) -> list[str]:
        """Names of all registered classes, sorted."""
        return sorted(self.classes)

    def build(self, name: str, **cfg: object) -> nn.Module:
        """Instantiate the class registered as ``name`` with keyword arguments ``cfg``.

        Raises:
            ValueError: if nothing is registered under ``name`` (the message lists the valid names).
        """
        if name not in self.classes:
            raise ValueError(f"unknown {self.kind} {name!r}; valid names: {', '.join(self.names())}")
        return self.classes[name](**cfg)
