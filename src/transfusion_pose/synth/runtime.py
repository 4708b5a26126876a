"""Process settings for rendering processes: single-threaded BLAS and a heap that stays.

The renderer does many small (N,3)@(3,) products. A multi-threaded OpenBLAS wakes its thread pool
for each, and on a loaded machine that made a training pair 5-20x slower. Call
limit_blas_threads() once in a process that only renders (a script, a DataLoader worker's
worker_init_fn); it is not done on import because it would also throttle torch/numpy math of
the process that imports the package. Setting OMP_NUM_THREADS=1 / OPENBLAS_NUM_THREADS=1 before
numpy is imported has the same effect.
"""
import ctypes
import importlib


def _loaded_libraries():
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if ".so" in line and "/" in line}
    except OSError:
        return []
    return sorted(p for p in paths if "blas" in p.lower() or "gomp" in p.lower())


def limit_blas_threads(n=1):
    """Set the thread count of every loaded OpenBLAS (and OpenMP) library; returns how many
    libraries were changed (0 where none is found, e.g. not Linux)."""
    if n < 1:
        raise ValueError(f"limit_blas_threads: n must be >= 1, got {n}")
    importlib.import_module("numpy")  # its BLAS must be loaded before we look for it
    changed = 0
    for path in _loaded_libraries():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("openblas_set_num_threads", "omp_set_num_threads"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn(ctypes.c_int(int(n)))
                changed += 1
    return changed


def keep_heap():
    """Ask glibc to serve big arrays from the heap and never give memory back, so repeated
    renders reuse warm pages (on some VMs touching fresh pages costs more than the rendering).
    Same as MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295; returns False off glibc."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_max = -1, -4
    ok = libc.mallopt(m_mmap_max, 0) == 1
    return bool(libc.mallopt(m_trim_threshold, 2 ** 31 - 1) == 1 and ok)


def tune_for_rendering():
    """limit_blas_threads(1) and keep_heap(): call once at the start of a rendering process."""
    limit_blas_threads(1)
    keep_heap()
