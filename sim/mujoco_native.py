"""MuJoCo's C stepping functions for compiled loops: the library the Python bindings loaded, found and checked.

A numba loop that steps a model itself (``mj_step1`` → forces → ``mj_fwdVelocity`` → ``mj_step2``) pays no
Python per step: no ``mj_step`` call, no passive callback entry, no unboxing of the force kernels' arrays
(*measured* ~50 µs of a ~280 µs knee step). It must call the very library instance the bindings use (the global
callbacks and the model and data pointers belong to it), so the library is opened with ``RTLD_NOLOAD``: only an
already loaded ``libmujoco`` is accepted, never a second copy.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco

__all__ = ["NativeStepping", "native_stepping"]


@dataclass(frozen=True)
class NativeStepping:
    """Addresses of ``mj_step1``, ``mj_fwdVelocity`` and ``mj_step2`` (each ``void f(const mjModel*, mjData*)``)
    in the loaded library."""

    step1: int
    fwd_velocity: int
    step2: int
    library: str


def native_stepping() -> NativeStepping | None:
    """The entry points, or None when the bindings' library cannot be found among the loaded ones or
    ``KNEESIM_NATIVE_STEPPING=0`` is set (read on every call; benchmarks compare both ways in one process): the
    callers then step from Python with the passive callback."""
    if os.environ.get("KNEESIM_NATIVE_STEPPING", "1") == "0":
        return None
    return _loaded_entry_points()


@cache
def _loaded_entry_points() -> NativeStepping | None:
    package = Path(mujoco.__file__).parent
    for path in sorted(package.glob("libmujoco.so*")) + sorted(package.glob("libmujoco*.dylib")):
        try:
            lib = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue  # not the loaded one
        names = ("mj_step1", "mj_fwdVelocity", "mj_step2")
        step1, fwd_velocity, step2 = (ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in names)
        if step1 and fwd_velocity and step2:
            return NativeStepping(step1=int(step1), fwd_velocity=int(fwd_velocity), step2=int(step2), library=str(path))
    return None
