"""Where a report comes from: versions, the design's hash, the machine, and the one timestamp."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
from importlib import metadata

from dracon import __version__

__all__ = ["provenance", "design_hash", "timestamp", "PACKAGES"]

PACKAGES = ("casadi", "control", "sympy", "numpy", "scipy", "matplotlib", "python-flint")


def design_hash(design_dict):
    """sha256 of the design step's JSON form, keys sorted, without the source path.

    Parameters
    ----------
    design_dict : dict
        ``DesignResult.to_dict()``.

    Returns
    -------
    str
        64 hex digits.
    """
    body = {k: v for k, v in design_dict.items() if k != "source"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _version(package):
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def _cpu():
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def provenance(design_dict=None, codegen_hash=None):
    """Versions and machine (no timestamp: see :func:`timestamp`).

    Parameters
    ----------
    design_dict : dict, optional
    codegen_hash : str, optional
        The C sources' content hash (codegen), when it ran.

    Returns
    -------
    dict
    """
    return {
        "dracon": __version__,
        "design_hash": None if design_dict is None else design_hash(design_dict),
        "codegen_hash": codegen_hash,
        "packages": {p: _version(p) for p in PACKAGES},
        "python": platform.python_version(),
        "machine": {"system": platform.system(), "release": platform.release(), "arch": platform.machine(),
                    "cpu": _cpu(), "cpus": os.cpu_count()},
    }


def timestamp():
    """The report's one timestamp (UTC, ISO 8601); ``SOURCE_DATE_EPOCH`` fixes it for reproducible builds."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is not None and epoch.isdigit():
        t = _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc)
    else:
        t = _dt.datetime.now(_dt.timezone.utc)
    return t.isoformat(timespec="seconds")
