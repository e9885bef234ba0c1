"""On-disk cache of offline tubes (Alg. 5.2), keyed by everything the tube depends on.

Location: ``$DRHC_ENV_CACHE`` if set, else ``$XDG_CACHE_HOME/drhc-env``, else
``~/.cache/drhc-env``; entries are ``tubes/<sha256 of the key>.json``. Each entry stores its full
key next to the values, and a load compares the stored key with the requested one, so an entry
of another model, parameter set, μ, d or horizon is never reused (not even on a hash collision
or a hand-edited file).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

CACHE_ENV = "DRHC_ENV_CACHE"
CACHE_VERSION = 1
"""Bumped whenever the tube computation changes what it returns."""


def cache_dir() -> Path:
    """The cache root (see the module docstring); not created here."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "drhc-env"


def _canonical(key: dict[str, Any]) -> str:
    return json.dumps({"version": CACHE_VERSION, **key}, sort_keys=True, separators=(",", ":"))


def cache_path(key: dict[str, Any], root: Path | None = None) -> Path:
    """Path of the entry for ``key`` (a JSON-serializable dict)."""
    digest = hashlib.sha256(_canonical(key).encode()).hexdigest()
    return (root or cache_dir()) / "tubes" / f"{digest}.json"


def load(key: dict[str, Any], root: Path | None = None) -> dict[str, Any] | None:
    """The cached values for ``key``, or ``None`` (missing, unreadable or another key)."""
    path = cache_path(key, root)
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("key") != json.loads(_canonical(key)):
        return None
    values = entry.get("values")
    return values if isinstance(values, dict) else None


def store(key: dict[str, Any], values: dict[str, Any], root: Path | None = None) -> Path:
    """Write ``values`` for ``key`` atomically; returns the entry's path."""
    path = cache_path(key, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"key": json.loads(_canonical(key)), "values": values}))
    tmp.replace(path)
    return path
