"""`python -m handover_cli`, as torchrun runs the command line."""

from handover_cli.app import app

app()
