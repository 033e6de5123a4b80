"""Safe output files: one atomic writer for every file the project writes, safe file names, paths kept
inside an output folder.

``atomic_write`` creates a fresh temporary file in the target's folder with ``O_CREAT | O_EXCL`` (so a
planted file or symlink of that name is never opened, let alone followed), writes and fsyncs it, gives it
the usual permissions (0666 less the umask, not ``mkstemp``'s 0600) and renames it over the target: a
rename replaces a symlink at the target itself, never the file it points to, and a crash at any moment
leaves either the old file or the new one.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

#: Temporary files are named ``.<target name>.<random>`` + this suffix; ``remove_stale_temps`` finds them.
TEMP_SUFFIX = ".part"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(
    path: str | os.PathLike[str],
    data: bytes | str | Callable[[IO[bytes]], None],
    root: str | os.PathLike[str] | None = None,
) -> Path:
    """Write ``data`` (bytes, text as UTF-8, or a function writing to a binary file) to ``path`` atomically;
    with ``root``, refuse (ValueError) a ``path`` whose folder resolves outside ``root``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if root is not None:
        inside(root, path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:100]}.", suffix=TEMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode() if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
            os.fchmod(fh.fileno(), 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str, root: str | os.PathLike[str] | None = None) -> None:
    """Write ``text`` to ``path`` atomically (``atomic_write``)."""
    atomic_write(path, text, root)


def remove_stale_temps(folder: str | os.PathLike[str]) -> list[Path]:
    """Delete temporary files that a killed writer left in ``folder`` and its sub-folders; the deleted paths."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    stale = [p for p in folder.rglob(f".*{TEMP_SUFFIX}") if p.is_file() or p.is_symlink()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def check_output_folder(out: Path, overwrite: bool) -> None:
    """Refuse an ``--out`` that is a file, or a non-empty folder unless ``overwrite``; clear a killed run's
    temporary files from it."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"output folder {str(out)!r} exists and is not empty; pass --overwrite to write into it")
    remove_stale_temps(out)


def safe_name(name: str, default: str = "unnamed") -> str:
    """``name`` as one safe file name: no folder separators, no leading dot, only ``[A-Za-z0-9._-]``, at most
    100 characters (``"/abs/dir/notes"`` -> ``"abs_dir_notes"``, ``"../x"`` -> ``"x"``)."""
    text = _UNSAFE.sub("_", str(name)).strip("._-")
    return text[:100] or default


def inside(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """``path`` if it resolves (symlinks followed) inside ``root``, else ValueError naming both."""
    root_r = Path(root).resolve()
    resolved = Path(path).resolve()
    if resolved != root_r and root_r not in resolved.parents:
        raise ValueError(f"refusing to write {str(path)!r}: it resolves to {str(resolved)!r}, outside {str(root)!r}")
    return Path(path)
