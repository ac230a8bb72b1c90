"""Atomic, checksummed, byte-deterministic file writes (docs/DESIGN.md, "Reliability").

Datasets and checkpoints must survive a kill at any point and a resumed run must produce the same
bytes as an uninterrupted one, so every write goes to a temp file in the target directory, is
fsynced and then ``os.replace``d over the target (atomic on POSIX), and archives carry no
timestamps.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile

import numpy as np

# Fixed zip member time: np.savez stamps the current time, which would make two runs that
# produce identical arrays differ in bytes and checksum.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def public_tempfile(directory, prefix: str = "", suffix: str = "") -> tuple[int, str]:
    """``tempfile.mkstemp`` with the permissions a plain ``open`` would give (umask applied):
    mkstemp makes 0600 files, and results, figures and datasets are for everyone to read."""
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=prefix, suffix=suffix)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return fd, tmp


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the whole new one."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = public_tempfile(d, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        # make the rename itself durable (a power cut must not bring back the old file)
        dfd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())


def npz_bytes(arrays: dict) -> bytes:
    """Deflated .npz archive of ``arrays`` (readable by ``np.load``), identical bytes for
    identical arrays."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(arrays[name]),
                                          allow_pickle=False)
    return buf.getvalue()


def load_npz_bytes(data: bytes) -> dict:
    """Inverse of ``npz_bytes``; zip CRCs catch corruption that a checksum was not given for."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def read_json(path, error: type, what: str):
    """Parse the JSON file ``path``; a missing, unreadable or corrupted file raises ``error``
    with a message naming ``what`` and the file."""
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError as e:
        raise error(f"{what} {path} does not exist") from e
    except (OSError, ValueError) as e:
        raise error(f"{what} {path} is unreadable, corrupted or truncated: {e}") from e
