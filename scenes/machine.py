"""What of this machine can make two generations (or two runs) of one config differ in bits.

Recorded in a generated dataset's ``nvs_meta.json`` (``generated_on``) and in a result record's
``machine`` block (docs/design.md §12): NumPy's SIMD level (its array kernels dispatch per CPU),
the CPU's vector extensions (from ``/proc/cpuinfo``) and, where a renderer ran, the OpenGL
renderer strings (Mesa's llvmpipe names its version and vector width there). NumPy only, so a
generation never imports torch; every probe returns None where it cannot tell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CPUINFO = Path("/proc/cpuinfo")
# Flag prefixes that name a vector extension (x86: SSE/AVX/FMA/AMX; Arm: NEON/ASIMD/SVE).
VECTOR_FLAG_PREFIXES = ("sse", "ssse", "avx", "fma", "amx", "asimd", "neon", "sve")


def numpy_simd() -> dict | None:
    """NumPy's compiled-in baseline and the dispatch targets this CPU runs, e.g.
    ``{"baseline": ["X86_V2"], "dispatched": ["X86_V3"]}``; None where NumPy does not say."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        try:
            from numpy.core import _multiarray_umath as umath
        except ImportError:
            return None
    baseline = getattr(umath, "__cpu_baseline__", None)
    dispatch = getattr(umath, "__cpu_dispatch__", None)
    features = getattr(umath, "__cpu_features__", None)
    if baseline is None or dispatch is None or features is None:
        return None
    return {
        "numpy": np.__version__,
        "baseline": list(baseline),
        "dispatched": [name for name in dispatch if features.get(name)],
    }


def cpu_vector_extensions(cpuinfo: Path = CPUINFO) -> list[str] | None:
    """The vector extensions among the CPU's flags (``avx2``, ``avx512f``, ...), sorted; None
    where the flags cannot be read (no ``/proc/cpuinfo``)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):  # x86, Arm
            return sorted({f for f in value.split() if f.startswith(VECTOR_FLAG_PREFIXES)})
    return None


def gl_strings() -> dict | None:
    """The current OpenGL context's vendor, renderer and version strings (Mesa's llvmpipe:
    ``llvmpipe (LLVM 15.0.7, 256 bits)``, ``4.5 (Core Profile) Mesa 23.2.1``); None without a
    current context or PyOpenGL."""
    try:
        from OpenGL import GL

        out = {}
        for key, name in (("vendor", GL.GL_VENDOR), ("renderer", GL.GL_RENDERER)):
            out[key] = GL.glGetString(name)
        out["version"] = GL.glGetString(GL.GL_VERSION)
    except Exception:  # no context, no library: say nothing rather than fail a generation
        return None
    if any(v is None for v in out.values()):
        return None
    return {k: v.decode(errors="replace") for k, v in out.items()}


def generation_machine(gl: dict | None = None) -> dict:
    """What ``nvs_meta.json`` records of the machine that generated a dataset."""
    return {
        "opengl": gl,
        "numpy_simd": numpy_simd(),
        "cpu_vector_extensions": cpu_vector_extensions(),
    }
