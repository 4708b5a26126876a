"""What this CPU can do for the maths: ISA flags, the OpenBLAS kernel in use, native bf16.

OpenBLAS 0.3.21 (Debian 12) does not know recent Xeons (e.g. family 6 model 207) and falls back
to its generic Prescott kernels there: fp32 GEMM runs at ~1/4 of the AVX-512 kernels' speed,
with the same results. On AMD Zen 4/5 it picks its AVX2 Haswell kernels (later OpenBLAS versions
use the AVX-512 ones there): half the speed of SkylakeX, measured on a Zen 5 EPYC. OpenBLAS reads OPENBLAS_CORETYPE once, when the library is loaded, so
the fix is an environment variable set before numpy/torch load; `reexec_with_fast_blas()` does
that for the CLIs (it re-executes the process once). test_cpu.py checks that the chosen kernel
computes a GEMM correctly against float64 on this machine.

bf16: oneDNN runs bf16 GEMMs and convolutions on AMX (amx_bf16) or AVX512-BF16 units; without
them it emulates bf16 with fp32 maths plus conversions, slower than plain fp32.
"""
import ctypes
import os
import sys

# Kernels without AVX-512 that OpenBLAS 0.3.21 may pick on an x86-64 CPU that has it: the generic
# ones for CPUs its tables do not know, the AVX2 ones for AMD Zen 4/5.
GENERIC_CORES = ("Prescott", "Core2", "Nehalem", "Katmai", "Coppermine", "Northwood", "Banias")
AVX2_CORES = ("Haswell", "Zen")
AVX512_CORE = "SkylakeX"
_REEXEC_MARK = "TRANSFUSION_POSE_BLAS_REEXEC"


def cpu_flags(cpuinfo="/proc/cpuinfo"):
    """The ISA flags of the first CPU (empty set where /proc/cpuinfo is unreadable)."""
    try:
        with open(cpuinfo) as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def native_bf16(flags=None):
    """(True, unit) where the CPU computes bf16 natively, else (False, reason)."""
    flags = cpu_flags() if flags is None else flags
    if "amx_bf16" in flags:
        return True, "AMX-BF16"
    if "avx512_bf16" in flags:
        return True, "AVX512-BF16"
    return False, "this CPU has neither AMX-BF16 nor AVX512-BF16 (bf16 would be emulated, slower than fp32)"


def resolve_precision(requested, flags=None):
    """'bf16' | 'fp32' | 'auto' -> (precision, note). auto is bf16 where the CPU has it."""
    if requested not in ("auto", "bf16", "fp32"):
        raise ValueError(f"precision: expected auto, bf16 or fp32, got {requested!r}")
    ok, why = native_bf16(flags)
    if requested == "fp32":
        return "fp32", "fp32 (requested)"
    if requested == "bf16":
        return "bf16", f"bf16 on {why}" if ok else f"bf16 (requested; {why})"
    return ("bf16", f"bf16 on {why}") if ok else ("fp32", f"fp32: {why}")


def _openblas():
    for name in ("libblas.so.3", "libopenblas.so.0"):
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        if hasattr(lib, "openblas_get_corename"):
            lib.openblas_get_corename.restype = ctypes.c_char_p
            return lib
    return None


def blas_core():
    """The kernel family OpenBLAS chose in this process ('SkylakeX', 'Prescott', ...), or
    'not OpenBLAS' where the BLAS in use is another one (reference BLAS, MKL)."""
    lib = _openblas()
    if lib is None:
        return "not OpenBLAS"
    return lib.openblas_get_corename().decode()


def fast_blas_core(core, flags):
    """The OPENBLAS_CORETYPE to set, or None where `core` is already right for the CPU."""
    if core in GENERIC_CORES + AVX2_CORES and "avx512f" in flags and "avx512bw" in flags:
        return AVX512_CORE
    return None


def reexec_with_fast_blas(argv=None, environ=None):
    """Call first thing in a CLI (before numpy/torch are imported). Where OpenBLAS fell back to
    a generic kernel on an AVX-512 CPU and the user did not choose OPENBLAS_CORETYPE, restart
    this process once with OPENBLAS_CORETYPE=SkylakeX and say so on stderr. Returns the core in
    use when it returns."""
    environ = os.environ if environ is None else environ
    core = blas_core()
    if "OPENBLAS_CORETYPE" in environ or environ.get(_REEXEC_MARK):
        return core
    choice = fast_blas_core(core, cpu_flags())
    if choice is None:
        return core
    print(f"OpenBLAS chose its {core} kernels (no AVX-512) on this AVX-512 CPU; restarting with "
          f"OPENBLAS_CORETYPE={choice} (verified by test_cpu.py)", file=sys.stderr, flush=True)
    env = dict(environ, OPENBLAS_CORETYPE=choice, **{_REEXEC_MARK: "1"})
    argv = list(sys.argv if argv is None else argv)
    os.execve(sys.executable, [sys.executable] + argv, env)
    return core  # not reached
