"""The `handover-ml` command line: parse, load config, call the stage, report.

Thin by design: every command calls one stage function that the tests and `dvc.yaml`
call too. Our own errors become a one-line message and exit status 2; anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer

from handover_ml.errors import HandoverMLError

log = logging.getLogger("handover_ml")

app = typer.Typer(
    name="handover-ml",
    help=(
        "Robot-to-human blind handover: ingest wrist force/torque logs, train and "
        "evaluate release detectors, simulate handovers and replay the controller."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(fn: F) -> F:
    """Turn the project's errors into `error: <message>` on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except HandoverMLError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Log warnings and errors only."),
) -> None:
    """Configure logging for every command."""
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr, force=True)





if __name__ == "__main__":  # `python -m handover_ml.cli` (torchrun uses this)
    app()
