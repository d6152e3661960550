"""The fingerprint of the code a study's draw ran with (docs/studies.md): a stored draw is reused only
by the same code (:mod:`.store`), and a worker running other code is told apart (:mod:`.runner`)."""

import hashlib
import os

import numpy as np

_FINGERPRINT: list = []


def code_fingerprint() -> str:
    """16 hex digits of SHA-256 over this package's files that affect a run (``*.py``, ``*.yaml``,
    models; by relative path and content) and the versions of Drake and NumPy; computed once per process."""
    if _FINGERPRINT:
        return _FINGERPRINT[0]
    import pydrake

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    digest = hashlib.sha256(f"drake {getattr(pydrake, '__version__', '?')} numpy {np.__version__}".encode())
    for dirpath, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith((".py", ".yaml", ".urdf", ".sdf", ".xml", ".obj")):
                path = os.path.join(dirpath, name)
                digest.update(os.path.relpath(path, root).encode() + b"\0")
                with open(path, "rb") as f:
                    digest.update(f.read() + b"\0")
    _FINGERPRINT.append(digest.hexdigest()[:16])
    return _FINGERPRINT[0]
