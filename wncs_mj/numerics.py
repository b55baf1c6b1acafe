"""Which float64 arithmetic this machine's numpy runs: what bit-exact references depend on.

numpy dispatches some float64 ufuncs by CPU: where AVX512_SKX is found, ``power`` (so the
cubic transmission's ``u**3``) and the trigonometric and exponential families run Intel's
SVML, elsewhere the C library's. Both are accurate to about an ulp, but not bit-equal, so
a digest or data hash made on one machine kind is not reproduced on the other (measured:
the cubic pendulum's collection and closed-loop traces differ, the tanh pendulum's and
the cart-pole's, which use neither, are bit-identical). Statistics are unaffected.
"""

from __future__ import annotations

AVX512_KIND: str = "avx512"
"""Machines whose numpy finds AVX512_SKX (SVML float64 ufuncs)."""
BASELINE_KIND: str = "no-avx512"
"""Every other machine (the C library's float64 ufuncs)."""


def float64_ufunc_kind() -> str:
    """:data:`AVX512_KIND` or :data:`BASELINE_KIND` for this machine's numpy."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features  # type: ignore[no-redef]
    return AVX512_KIND if features.get("AVX512_SKX", False) else BASELINE_KIND


__all__ = ["AVX512_KIND", "BASELINE_KIND", "float64_ufunc_kind"]
