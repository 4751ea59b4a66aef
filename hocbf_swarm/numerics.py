"""The numeric profile runs are computed under: fixed, so that a trajectory's hash means the
same on every host of a machine kind, not only on the host that made it.

numpy dispatches its loops to the widest SIMD extension the CPU has (AVX-512 on one host, AVX2
on the next), and the OpenBLAS bundled with it picks its kernels by CPU (SkylakeX, Haswell,
Zen). Elementwise +, -, *, / and sqrt are exact either way, but a transcendental function, a
dot product or a small matrix product can differ in its last bit, and a run's trajectory (a
QP's active set switching on such bits) then moves: on an AVX-512 host the pinned hashes of
tests/test_pinned_trajectories.py (made on AVX2 with the Haswell kernels) held for 33 of 52
cases. Both choices are read from the environment when numpy is first imported, so this
module sets them before that, when it can:

- `NPY_DISABLE_CPU_FEATURES`: numpy's dispatch up to AVX2 (x86-64-v3);
- `OPENBLAS_CORETYPE=Haswell`: OpenBLAS's AVX2 kernels.

Each is set only if unset (a user's own choice stands) and only if numpy has not been imported
yet (after that it would be read by child processes only, which would then compute with
another profile than this process: in-process and multi-process runs must agree). Importing
`hocbf_swarm` (whose `__init__` imports nothing else) applies it; `swarm`, its processes and
the pytest plugin all start there. `HOCBF_SWARM_NATIVE_NUMERICS=1` keeps the host's native
profile. A host without AVX2 cannot reach the reference profile; `profile()` says what a
process runs under, and summary.json records it (`numerics`).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import sys
from importlib import metadata

OPENBLAS_CORE = "Haswell"
# numpy >= 2.4 names its x86 levels; older releases name the AVX-512 features one by one
NUMPY_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
NUMPY_AVX512_OLD = "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR"
OPT_OUT = "HOCBF_SWARM_NATIVE_NUMERICS"


def _numpy_at_least_2_4() -> bool:
    try:
        major, minor = (int(x) for x in metadata.version("numpy").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return True
    return (major, minor) >= (2, 4)


def reference_environment() -> dict[str, str]:
    """The environment variables of the reference profile (module docstring)."""
    return {"NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512 if _numpy_at_least_2_4() else NUMPY_AVX512_OLD,
            "OPENBLAS_CORETYPE": OPENBLAS_CORE}


def apply() -> bool:
    """Set the reference profile's variables (each only if unset) while numpy is not yet
    imported; whether they were applied (False: opted out, or numpy came first)."""
    if os.environ.get(OPT_OUT) == "1" or "numpy" in sys.modules:
        return False
    for name, value in reference_environment().items():
        os.environ.setdefault(name, value)
    return True


@functools.lru_cache(maxsize=1)
def openblas_core() -> str | None:
    """The kernel family numpy's bundled OpenBLAS runs (None if it cannot be asked)."""
    import numpy as np

    for path in glob.glob(os.path.join(os.path.dirname(np.__file__) + ".libs", "libscipy_openblas*.so")):
        lib = ctypes.CDLL(path)
        for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


def numpy_simd() -> list[str]:
    """The SIMD extensions numpy dispatches to in this process (those the CPU has, less the
    disabled ones, which numpy reports as absent)."""
    from numpy._core import _multiarray_umath as umath

    return [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]


def profile() -> dict[str, object]:
    """What this process computes under: numpy's version and SIMD, OpenBLAS's kernels, and
    whether that is the reference profile (AVX-512 off, Haswell kernels)."""
    import numpy as np

    simd, core = numpy_simd(), openblas_core()
    avx512 = [f for f in simd if f.startswith(("AVX512", "X86_V4"))]
    return {"numpy": np.__version__, "numpy_simd": simd, "openblas_core": core,
            "reference": not avx512 and (core is None or core.lower() == OPENBLAS_CORE.lower())}
