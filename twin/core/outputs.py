"""Output paths of a command, checked before any work is done: one sentence when they cannot be made."""

from __future__ import annotations

from pathlib import Path

from twin.core.errors import UserError


def out_dir(path: str | Path) -> Path:
    """Create (if needed) and return an output directory.

    Raises
    ------
    UserError
        If it cannot be created (a file in the way, no permission, a read-only file system).
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"the output directory {p} is a file, not a directory.")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the output directory {p}: {exc.strerror or exc}.") from None
    return p


def out_file(path: str | Path) -> Path:
    """An output file's path, its directory created (if needed), checked before any work is done.

    Raises
    ------
    UserError
        If the path is a directory or its directory cannot be created.
    """
    p = Path(path)
    if p.is_dir():
        raise UserError(f"the output {p} is a directory, not a file.")
    out_dir(p.parent)
    return p
