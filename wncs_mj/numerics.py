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


def cpu_vendor() -> str:
    """``intel``, ``amd`` or ``other``: the CPU's vendor (``vendor_id`` of /proc/cpuinfo,
    else :func:`platform.processor`). The BLAS libraries under numpy, scipy and torch pick
    their kernels by it too (OpenBLAS: Haswell kernels on an AMD AVX512 machine where an
    Intel one gets SkylakeX; torch's MKL: its non-Intel path on AMD), so the last bits of
    a matrix product, and of every closed loop through one, differ by vendor as well."""
    import platform

    text = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            text = next((line for line in f if line.startswith("vendor_id")), "")
    except OSError:
        pass
    text = (text or platform.processor() or "").lower()
    if "intel" in text:
        return "intel"
    if "amd" in text:
        return "amd"
    return "other"


def machine_kind() -> str:
    """``<float64 ufunc kind>-<cpu vendor>`` (e.g. ``avx512-intel``): the key of the
    bit-exact references that go through BLAS (closed-loop trace digests). References of
    element-wise numpy only (dataset collections) key on :func:`float64_ufunc_kind`."""
    return f"{float64_ufunc_kind()}-{cpu_vendor()}"


__all__ = ["AVX512_KIND", "BASELINE_KIND", "cpu_vendor", "float64_ufunc_kind", "machine_kind"]
