"""Keeping numba's on-disk cache honest for kernels that call kernels of other files.

Numba keys a cached kernel on its *own* source file (modification time and size) only: a kernel that calls
compiled functions defined in another file keeps its stale machine code when only that other file changes
(numba documents this limitation). :func:`refresh_if_sources_changed` closes the gap: it stores a digest of the
sources a set of kernels depends on next to their cache, and flushes those kernels' cache entries when the
digest differs (they then recompile on first call and are cached again).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["refresh_if_sources_changed"]


def refresh_if_sources_changed(*, kernels: Sequence[Any], sources: Sequence[Path], name: str) -> bool:
    """Flush the disk cache of ``kernels`` (numba dispatchers with ``cache=True``) when ``sources`` changed.

    Args:
        kernels: dispatchers whose compiled code depends on ``sources``.
        sources: every file whose compiled functions they call (their own file included).
        name: a stamp name unique to this group of kernels.

    Returns:
        True if the cache was flushed. A read-only or missing cache directory is left alone (numba then does
        not cache either).
    """
    digest = hashlib.sha256()
    for source in sources:
        digest.update(Path(source).read_bytes())
    stamp_text = digest.hexdigest()
    flushed = False
    for kernel in kernels:
        cache = getattr(kernel, "_cache", None)
        path = getattr(cache, "cache_path", None)
        if cache is None or path is None:
            continue
        stamp = Path(path) / f"{name}.{kernel.__name__}.sources-sha256"
        try:
            if stamp.exists() and stamp.read_text() == stamp_text:
                continue
            cache.flush()
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(stamp_text)
            flushed = True
        except OSError:
            continue
    return flushed
