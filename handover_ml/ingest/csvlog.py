"""The published CSV layout (dataset README of the reference implementation).

A test folder ``Test <N> - [<date> -- <time>]`` holds ``ft_sensor_data.csv`` (header
``fx,fy,fz,tx,ty,tz``; N and N·m) and optionally ``joint_states_data.csv`` (six joint
velocities in rad/s, same row count), plain or gzip-compressed, one reading per row
at 500 Hz with no timestamp column. The gripper opened at the last row.
"""

from __future__ import annotations

import gzip
import io
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from handover_core.errors import InputError

FT_STEM = "ft_sensor_data.csv"
JOINT_STEM = "joint_states_data.csv"
FT_COLUMNS = ("fx", "fy", "fz", "tx", "ty", "tz")
# The published recordings have no timestamps: one reading every 2 ms (README).
CSV_RATE_HZ = 500.0


@dataclass(frozen=True)
class CsvRecording:
    folder: Path
    ft_file: Path
    joint_file: Path | None
    wrench: np.ndarray  # (n, 6) float64
    joint_velocity: np.ndarray | None  # (n, 6) float64


def find_file(folder: Path, stem: str) -> Path | None:
    """`stem` or `stem.gz` inside `folder`; both present is ambiguous."""
    plain, gz = folder / stem, folder / f"{stem}.gz"
    if plain.is_file() and gz.is_file():
        raise InputError(str(folder), f"both {stem} and {stem}.gz exist; keep one")
    if plain.is_file():
        return plain
    if gz.is_file():
        return gz
    return None


def is_test_folder(folder: Path) -> bool:
    return folder.is_dir() and any((folder / n).is_file() for n in (FT_STEM, f"{FT_STEM}.gz"))


def _read_bytes(path: Path) -> bytes:
    try:
        raw = path.read_bytes()
        if path.suffix == ".gz":
            return gzip.decompress(raw)
        return raw
    except (EOFError, gzip.BadGzipFile, zlib.error) as err:
        raise InputError(str(path), f"truncated or corrupt gzip file ({err})") from None
    except OSError as err:
        raise InputError(str(path), f"cannot read ({err.strerror or err})") from None


def read_table(path: Path, expected: tuple[str, ...] | None, n_columns: int) -> np.ndarray:
    """Read one CSV of floats; every defect is an InputError naming the file."""
    data = _read_bytes(path)
    if not data.strip():
        raise InputError(str(path), "empty file")
    header = data.split(b"\n", 1)[0].decode("utf-8", "replace").strip().split(",")
    header = [h.strip() for h in header]
    if expected is not None and tuple(header) != expected:
        missing = [c for c in expected if c not in header]
        extra = [c for c in header if c not in expected]
        detail = []
        if missing:
            detail.append(f"missing {','.join(missing)}")
        if extra:
            detail.append(f"unexpected {','.join(extra)}")
        if not detail:
            detail.append("columns out of order")
        raise InputError(
            str(path),
            f"header {','.join(header)}: {'; '.join(detail)} (expected {','.join(expected)})",
        )
    if len(header) != n_columns:
        raise InputError(str(path), f"{len(header)} columns, expected {n_columns}")
    try:
        frame = pd.read_csv(io.BytesIO(data), dtype=np.float64, engine="c")
    except pd.errors.ParserError as err:
        raise InputError(str(path), f"malformed row ({_short(err)})") from None
    except ValueError:
        raise InputError(str(path), _first_non_numeric(data, header)) from None
    values = frame.to_numpy(np.float64)
    if values.shape[0] == 0:
        raise InputError(str(path), "no readings after the header")
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(
            str(path),
            f"missing, NaN or infinite value in line {row + 2}, column {header[col]}",
        )
    return values


def _short(err: Exception) -> str:
    return str(err).strip().splitlines()[-1]


def _first_non_numeric(data: bytes, header: list[str]) -> str:
    frame = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False, engine="c")
    for col in frame.columns:
        as_num = pd.to_numeric(frame[col], errors="coerce")
        bad = as_num.isna() & (frame[col].str.strip() != "")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            return f"non-numeric cell {frame[col].iloc[row]!r} in line {row + 2}, column {col}"
    return "non-numeric cell"


def read_test_folder(folder: Path) -> CsvRecording:
    """Read one test folder of the published layout."""
    ft_file = find_file(folder, FT_STEM)
    if ft_file is None:
        raise InputError(str(folder), f"no {FT_STEM}[.gz] in folder")
    wrench = read_table(ft_file, FT_COLUMNS, 6)
    joint_file = find_file(folder, JOINT_STEM)
    joints = None
    if joint_file is not None:
        joints = read_table(joint_file, None, 6)
        if joints.shape[0] != wrench.shape[0]:
            raise InputError(
                str(folder),
                f"{ft_file.name} has {wrench.shape[0]} rows but {joint_file.name} has "
                f"{joints.shape[0]}",
            )
    return CsvRecording(folder, ft_file, joint_file, wrench, joints)


def read_object_table(root: Path) -> dict[str, str]:
    """Folder name → object from the published ``episodes.csv`` table, if present."""
    table = root / "episodes.csv"
    if not table.is_file():
        return {}
    try:
        frame = pd.read_csv(table, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as err:
        raise InputError(str(table), f"unreadable object table ({_short(err)})") from None
    if not {"folder", "object"} <= set(frame.columns):
        return {}
    return {Path(f).name: o for f, o in zip(frame["folder"], frame["object"], strict=True) if o}
