"""CPU capabilities: bf16 detection, the precision choice, and the OpenBLAS kernel fix."""
import os
import subprocess
import sys

import pytest

from transfusion_pose import cpu

SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "src")
AVX512 = {"avx512f", "avx512bw", "avx2", "sse4_2"}


def test_native_bf16_from_flags():
    assert cpu.native_bf16(AVX512 | {"amx_bf16", "amx_tile"}) == (True, "AMX-BF16")
    assert cpu.native_bf16(AVX512 | {"avx512_bf16"}) == (True, "AVX512-BF16")
    ok, why = cpu.native_bf16(AVX512)
    assert not ok and "AMX-BF16" in why and "emulated" in why


def test_resolve_precision():
    amx = AVX512 | {"amx_bf16"}
    assert cpu.resolve_precision("auto", amx)[0] == "bf16"
    precision, note = cpu.resolve_precision("auto", AVX512)
    assert precision == "fp32" and "neither" in note  # falls back, saying why
    assert cpu.resolve_precision("bf16", AVX512)[0] == "bf16"  # asked for: emulated, but honoured
    assert cpu.resolve_precision("fp32", amx)[0] == "fp32"
    with pytest.raises(ValueError, match="precision"):
        cpu.resolve_precision("fp16", amx)


def test_fast_blas_core_only_for_kernels_without_avx512_on_avx512():
    assert cpu.fast_blas_core("Prescott", AVX512) == "SkylakeX"
    assert cpu.fast_blas_core("Haswell", AVX512) == "SkylakeX"  # Zen 4/5: 2x measured on Zen 5
    assert cpu.fast_blas_core("SkylakeX", AVX512) is None
    assert cpu.fast_blas_core("Haswell", {"avx2"}) is None      # a real Haswell: keep it
    assert cpu.fast_blas_core("Prescott", {"avx2"}) is None     # no AVX-512: nothing better


def test_reexec_sets_the_coretype_once(monkeypatch):
    calls = []
    monkeypatch.setattr(cpu, "blas_core", lambda: "Prescott")
    monkeypatch.setattr(cpu, "cpu_flags", lambda: AVX512)
    monkeypatch.setattr(cpu.os, "execve", lambda exe, argv, env: calls.append((argv, env)))
    cpu.reexec_with_fast_blas(["train.py", "--steps", "3"], environ={"HOME": "/root"})
    (argv, env), = calls
    assert argv[1:] == ["train.py", "--steps", "3"]
    assert env["OPENBLAS_CORETYPE"] == "SkylakeX" and env["HOME"] == "/root"
    calls.clear()  # the restarted process, or a user's own choice, is left alone
    cpu.reexec_with_fast_blas(["x"], environ=env)
    cpu.reexec_with_fast_blas(["x"], environ={"OPENBLAS_CORETYPE": "Prescott"})
    assert calls == []


def _run(code, **env):
    full = dict(os.environ, PYTHONPATH=SRC, **env)
    full.pop("TRANSFUSION_POSE_BLAS_REEXEC", None)
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True,
                          check=True).stdout.strip()


GEMM_CHECK = """
import numpy as np
from transfusion_pose import cpu
rng = np.random.default_rng(0)
a = rng.standard_normal((300, 257)).astype(np.float32)
b = rng.standard_normal((257, 301)).astype(np.float32)
ref = a.astype(np.float64) @ b.astype(np.float64)
err = np.abs(a @ b - ref).max() / np.abs(ref).max()
print(cpu.blas_core(), err)
"""


@pytest.mark.skipif(cpu.blas_core() == "not OpenBLAS", reason="the BLAS in use is not OpenBLAS")
def test_blas_core_reports_a_forced_generic_kernel():
    core, err = _run(GEMM_CHECK, OPENBLAS_CORETYPE="Prescott").split()
    assert core == "Prescott" and float(err) < 1e-5


@pytest.mark.skipif(not AVX512 - {"avx2", "sse4_2"} <= cpu.cpu_flags(),
                    reason="no AVX-512 on this CPU: the SkylakeX kernels cannot run")
@pytest.mark.skipif(cpu.blas_core() == "not OpenBLAS", reason="the BLAS in use is not OpenBLAS")
def test_skylakex_kernel_gemm_matches_float64():
    core, err = _run(GEMM_CHECK, OPENBLAS_CORETYPE="SkylakeX").split()
    assert core == "SkylakeX"
    assert float(err) < 1e-5  # float32 rounding of a 257-term dot product, nothing more
