"""One-line error reports for the Hydra commands (``t4m-train``, ``t4m-eval``).

A mistake in the command line or the data (a missing value, an unknown option, a file that is not there)
ends the command with one line on stderr that says what is wrong and how to fix it, exit status 2 for a
command line that cannot run and 1 for a run that failed. ``HYDRA_FULL_ERROR=1`` shows the traceback
instead. Errors of other kinds (bugs) keep their traceback.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from hydra.errors import (
    ConfigCompositionException,
    HydraException,
    MissingConfigException,
    OverrideParseException,
)
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from t4m.compat.loading import CheckpointMismatchError

__all__ = ["USER_ERRORS", "UsageError", "describe", "one_line_errors", "run_hydra_command"]

FULL_ERROR_ENV = "HYDRA_FULL_ERROR"
SLURM_EXTRA = (
    'pip install hydra-submitit-launcher (the slurm extra; from a checkout: pip install -e ".[slurm]")'
)

USER_ERRORS: tuple[type[BaseException], ...] = (
    FileNotFoundError,
    ValueError,
    HydraException,
    OmegaConfBaseException,
    CheckpointMismatchError,
    FloatingPointError,  # t4m.training.callbacks.NonFiniteLossError
)
"""What a user can fix from the command line: the project raises these with a message that says how."""

F = TypeVar("F", bound=Callable[..., Any])


class UsageError(ValueError):
    """A command line the command cannot run (exit status 2); printed after ``PROG: error:`` unless the
    message starts with the command's name."""


class _Reported(BaseException):
    """Carries a user error out of a Hydra job: Hydra's job runner catches ``Exception`` only, and would
    print its own report first."""

    def __init__(self, error: BaseException) -> None:
        super().__init__(error)
        self.error = error


def one_line_errors(task_function: F) -> F:
    """Decorate a ``@hydra.main`` task function so :func:`run_hydra_command` reports its user errors."""

    @functools.wraps(task_function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return task_function(*args, **kwargs)
        except USER_ERRORS as err:
            if _full_error_asked():
                raise
            raise _Reported(err) from err

    return wrapper  # type: ignore[return-value]


_FORCED = "_T4M_FORCED_FULL_ERROR"
"""Set beside ``HYDRA_FULL_ERROR`` by :func:`run_hydra_command` (not by the user), also for the processes
the run starts (DDP ranks), which then report their errors the same way."""


def _full_error_asked() -> bool:
    """The user set ``HYDRA_FULL_ERROR=1`` (tracebacks wanted)."""
    return os.environ.get(FULL_ERROR_ENV) == "1" and os.environ.get(_FORCED) != "1"


_DETAIL_LINES = ("full_key:", "object_type=", "reference_type=")
"""OmegaConf's trailing detail lines, left out of the one-line message."""


def _text(error: BaseException) -> str:
    """``error``'s message on one line: its lines joined, OmegaConf's details and Hydra's config search path
    left out, a list of available options comma-separated."""
    lines = []
    for line in str(error).splitlines():
        if line.startswith("Config search path"):
            break
        if line.strip() and not line.strip().startswith(_DETAIL_LINES):
            lines.append(line)
    text = ""
    for line in lines:
        if line.startswith(("\t", "  ")) and text.endswith((":", ",")):
            text += " " + line.strip() + ","
        else:
            text = (text.rstrip(",") + " " + line.strip()).strip()
    return text.rstrip(",")


def describe(prog: str, error: BaseException) -> tuple[str, int]:
    """(one-line message, exit status) of a user error of command ``prog``: 2 for a command line that
    cannot run (a missing value, an unknown option or key), 1 for a failed run."""
    if isinstance(error, UsageError):
        message = str(error)
        return (message if message.startswith(f"{prog} ") else f"{prog}: error: {message}"), 2
    if isinstance(error, MissingConfigException) and "submitit" in str(error):
        return (
            f"{prog}: error: hydra/launcher=local and hydra/launcher=slurm need Hydra's submitit launcher: "
            f"{SLURM_EXTRA}",
            2,
        )
    if isinstance(error, MissingMandatoryValue):
        key = getattr(error, "full_key", None) or "a value"
        return f"{prog}: error: {key} has no value (???): pass {key}=...", 2
    usage = isinstance(error, ConfigCompositionException | OverrideParseException)
    cause = error.__cause__
    if isinstance(error, HydraException) and isinstance(cause, USER_ERRORS):
        if not isinstance(cause, OmegaConfBaseException):  # instantiation: the constructor's own message
            return f"{prog}: error: {_text(cause)}", 2 if usage else 1
        return f"{prog}: error: {_text(error)} ({_text(cause)})", 2
    return f"{prog}: error: {_text(error)}", 2 if usage or isinstance(error, OmegaConfBaseException) else 1


def run_hydra_command(prog: str, hydra_main: Callable[[], Any]) -> None:
    """Run a ``@hydra.main`` function (its task decorated with :func:`one_line_errors`); a user error
    exits with its one-line message on stderr (:func:`describe`) unless ``HYDRA_FULL_ERROR=1``."""
    if _full_error_asked():
        hydra_main()
        return
    before = {name: os.environ.get(name) for name in (FULL_ERROR_ENV, _FORCED)}
    os.environ[FULL_ERROR_ENV] = os.environ[_FORCED] = "1"  # Hydra re-raises composition errors to us
    try:
        hydra_main()
    except _Reported as reported:
        _exit(prog, reported.error)
    except USER_ERRORS as err:
        _exit(prog, err)
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _exit(prog: str, error: BaseException) -> None:
    message, status = describe(prog, error)
    print(message, file=sys.stderr)
    raise SystemExit(status) from None
