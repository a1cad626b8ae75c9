"""File names made from user input."""

from __future__ import annotations


def safe_name(name: str) -> str:
    """`name` as a file name: anything but letters, digits and -_. becomes _."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
