"""The on-disk cache of prepared meshes and convex pieces, and atomic writes into it.

A cache entry is written under a temporary name and renamed into place, so an interrupted
run never leaves one half-written, and two runs making the same entry both end with it.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path


def user_cache() -> Path:
    """``$XDG_CACHE_HOME/sgi_drake``, or ``~/.cache/sgi_drake``."""
    root = os.environ.get("XDG_CACHE_HOME")
    return (Path(root) if root else Path.home() / ".cache") / "sgi_drake"


def cache_roots(source_file: str | os.PathLike, cache_dir: str | os.PathLike | None = None) -> list[Path]:
    """Where a file's cache entries are looked up, in order: ``cache_dir`` if given, else
    ``.sgi_cache/`` beside ``source_file`` and then the user cache."""
    if cache_dir is not None:
        return [Path(cache_dir)]
    return [Path(source_file).resolve().parent / ".sgi_cache", user_cache()]


def usable_dir(folder: Path) -> bool:
    """Whether ``folder`` exists (made if needed) and is writable."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def create_unique(parent: Path, prefix: str, directory: bool = False) -> Path:
    """A new file (or folder) ``parent/prefix<random>.tmp``, made with the usual permissions
    (0666 / 0777 less the umask, unlike ``tempfile``'s private 0600 / 0700)."""
    for _ in range(100):
        candidate = parent / f"{prefix}{secrets.token_hex(6)}.tmp"
        try:
            if directory:
                os.mkdir(candidate, 0o777)
            else:
                os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return candidate
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name in {parent}")
