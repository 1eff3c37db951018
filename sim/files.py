"""Files of every workflow: the one atomic writer and the one content hash.

:func:`write_atomic` writes through a temporary file in the same folder and ``os.replace``, so
that a reader (another pytest-xdist worker, a sweep worker, a user's script) never sees half a
file; :func:`write_if_changed` leaves a file that already holds the text untouched, time stamp
included, so that a build that checks time stamps (Icarus in :mod:`cocotb_tools.runner`) or
inputs (Verilator's ``--skip-identical``) is skipped when nothing changed.

:func:`digest` is the SHA-256 that the build folders, the design stamp and the IP manifest
use: of some text and of files, each file counted with its name so that a renamed file is
another input.
"""

import hashlib
import os
import secrets
from pathlib import Path

__all__ = ["write_atomic", "write_if_changed", "digest", "sha256", "file_sha256"]


def write_atomic(path, data):
    """Write ``data`` (bytes or str) to ``path`` through a temporary file in its folder.

    ``open(..., "x")`` rather than ``mkstemp()`` gives the file the permissions of an ordinary
    one (umask). The temporary file is removed if anything fails, and the error is raised.
    """
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else bytes(data)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as f:
            f.write(raw)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_if_changed(path, text):
    """Write ``text`` to ``path`` (atomically) unless it already holds it; return ``path``."""
    path = Path(path)
    try:
        if path.read_text() == text:
            return path
    except (FileNotFoundError, UnicodeDecodeError):
        pass
    return write_atomic(path, text)


def digest(*parts, files=()):
    """SHA-256 hex digest of ``parts`` (str or bytes) and then of ``files``.

    Each part and each file is preceded by its length, and each file by its name, so that no
    two different inputs run together into the same bytes.
    """
    h = hashlib.sha256()
    for part in parts:
        raw = part.encode() if isinstance(part, str) else bytes(part)
        h.update(f"{len(raw)}\0".encode())
        h.update(raw)
    for path in files:
        path = Path(path)
        raw = path.read_bytes()
        h.update(f"{path.name}\0{len(raw)}\0".encode())
        h.update(raw)
    return h.hexdigest()


def sha256(data):
    """SHA-256 hex digest of ``data`` (bytes, or str as UTF-8): the hash of a file's contents
    in the IP folder's manifest."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else bytes(data)).hexdigest()


def file_sha256(path):
    """:func:`sha256` of the bytes of the file ``path``."""
    return sha256(Path(path).read_bytes())
