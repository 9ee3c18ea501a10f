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


def check_suffix(path: str | Path, formats: dict[str, str], option: str = "-o") -> str:
    """The suffix of ``path`` (lower case) if it is one of ``formats`` (suffix -> what is written), else a refusal:
    a file is written in the format its name says, or not at all.

    Raises
    ------
    UserError
        Naming the suffix and the formats that are written.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in formats:
        known = ", ".join(f"{s} ({what})" for s, what in formats.items())
        raise UserError(f"{option} {path}: '{suffix or 'no suffix'}' is not a format written here; name the file "
                        f"with one of {known}.")
    return suffix


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to the output file ``path`` (checked by :func:`out_file`) through a temporary file,
    so a failed write leaves no partial file and whatever was there before is kept.

    Raises
    ------
    UserError
        If the file cannot be written (no permission, a full or read-only file system).
    """
    p = out_file(path)
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(text)
        tmp.replace(p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"cannot write {p}: {exc.strerror or exc}.") from None
    return p


def remove_stale(out: str | Path, owned, written) -> list[Path]:
    """Delete the files an earlier run of the same command left in ``out`` that this run did not write.

    A command owns the names it writes (``owned``: file names in ``out``); after it has finished, the
    owned files it did not write this time (the learning controller's gains figures beside a PID run,
    the log a ``--no-log`` run did not write) would be read as this run's, so they go. Nothing else in
    the directory is touched, and nothing is removed before the new run has finished.

    Returns
    -------
    list of Path
        The files removed.
    """
    out = Path(out)
    keep = {Path(p).resolve() for p in written}
    removed = []
    for name in owned:
        p = out / name
        if p.is_file() and p.resolve() not in keep:
            p.unlink()
            removed.append(p)
    return removed


def stale_note(removed) -> str:
    """One line for stdout about :func:`remove_stale`'s work ('' when nothing was removed)."""
    if not removed:
        return ""
    return (f"removed {len(removed)} file(s) an earlier run had left there: "
            f"{', '.join(Path(p).name for p in removed)}")
