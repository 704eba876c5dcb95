"""Compile (and cache on disk) the numba kernels ahead of the first job: ``python -m sim.warmup``.

The first call of each kernel compiles it (~110 s in all on this machine, *measured*: the fused force callback is
one large function); with ``cache=True`` later processes load the machine code in ~2–3 s. Images and CI run this
once after installing, so no job pays for compilation. It runs 20 ms of the compression case on the built-in
parametric knee with and without menisci, so the kernels are compiled for exactly the argument types the
simulations use. Set ``NUMBA_CACHE_DIR`` to put the cache
somewhere writable when the package directory is not.
"""

from __future__ import annotations

import time


def warm_up() -> float:
    """Run a 20 ms compression with and without menisci (compiling every kernel it uses); returns the wall time, s."""
    from schemas import CompressionSpec, KneeModelSpec
    from sim.scenarios.compression import run

    start = time.perf_counter()
    run(KneeModelSpec(), CompressionSpec(ramp_time_s=0.02, settle_time_s=0.0, menisci="both", record_rate_hz=50.0))
    return time.perf_counter() - start


def main() -> None:
    """Entry point of ``python -m sim.warmup``."""
    print(f"numba kernels compiled and cached in {warm_up():.1f} s")


if __name__ == "__main__":
    main()
