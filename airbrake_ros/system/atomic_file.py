"""Writing a file so that readers see the old one or the new one, never a part."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_text_atomically(path, text: str, *, fsync: bool = True) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same directory.

    The temporary file is written (and fsync'ed, unless ``fsync`` is false) and moved over
    ``path`` with ``os.replace``; a failure at any stage leaves the previous file untouched
    and no temporary file behind. The new file keeps the mode of the file it replaces
    (0644 for a new one); with ``fsync`` the rename is made durable too where the
    directory can be opened. Raises OSError.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    try:
        mode = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mode = 0o644
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                    dir=str(directory))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as stream:
            stream.write(text)
            stream.flush()
            if fsync:
                os.fsync(stream.fileno())
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    if not fsync:
        return path
    try:  # make the rename itself durable; not possible everywhere
        dir_fd = os.open(str(directory), os.O_RDONLY)
    except OSError:
        return path
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)
    return path
