"""The `handover-ml` command line over every other package: one typer app
(`handover_cli.app`), one module per group of commands.

No other package imports it.
"""
