"""The CPU a run's floats came from: the manifest's ``machine`` entry.

Why it is recorded: the same config and seed give the same records *on the same CPU*. The
core's GEMMs (the gemm crate) pick their micro-kernels by instruction set and their
k-blocking from the cache geometry, so on another CPU the sums of a chunk can round
differently (measured: about 1e-7 in ``first_chunk`` on every record, and an episode's
step count now and then, between two x86 machines with the same code). The entry names
what that choice reads: the CPU model, its SIMD extensions and its cache sizes. A run
resumed or reused on a CPU whose entry differs is not refused (its records are still
valid draws of the same experiment) but said so (:func:`differences`), and the manifest
keeps both entries.

With ``--executor ray`` on a cluster the entry is the driver's; the episodes ran on the
workers' CPUs.

Example:
    >>> from prigo_harness.run.machine import differences, machine
    >>> m = machine()
    >>> sorted(m) == ["arch", "caches", "cores", "cpu", "simd"]
    True
    >>> differences(m, m)
    []
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any, Dict, List

#: The SIMD extensions the GEMM kernels dispatch on (x86 and Arm), as /proc/cpuinfo spells them.
SIMD_FLAGS = ("sse4_1", "sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512vl",
              "avx512dq", "avx512_bf16", "asimd", "sve", "sve2")
CACHE_ROOT = Path("/sys/devices/system/cpu/cpu0/cache")
#: The fields whose difference can change the floats (cores and arch are context).
COMPARED = ("cpu", "simd", "caches")


def _cpuinfo() -> Dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (Linux); empty elsewhere."""
    out: Dict[str, str] = {}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        if not line.strip():
            if out:
                break
            continue
        key, _, value = line.partition(":")
        out.setdefault(key.strip(), value.strip())
    return out


def _caches() -> Dict[str, str]:
    """cpu0's caches as {"L1d": "48K", "L1i": "32K", "L2": "1024K", ...} (Linux sysfs)."""
    out: Dict[str, str] = {}
    for index in sorted(CACHE_ROOT.glob("index*")):
        try:
            level, kind, size = ((index / f).read_text().strip() for f in ("level", "type", "size"))
        except OSError:
            continue
        suffix = {"Data": "d", "Instruction": "i"}.get(kind, "")
        out[f"L{level}{suffix}"] = size
    return out


def machine() -> Dict[str, Any]:
    """This machine's CPU: model, architecture, logical cores, the SIMD extensions of
    :data:`SIMD_FLAGS` it has, and its cache sizes. Fields it cannot read are empty."""
    info = _cpuinfo()
    flags = set((info.get("flags") or info.get("Features") or "").split())
    return {
        "cpu": info.get("model name") or info.get("CPU part") or platform.processor(),
        "arch": platform.machine(),
        "cores": os.cpu_count() or 0,
        "simd": [f for f in SIMD_FLAGS if f in flags],
        "caches": _caches(),
    }


def differences(here: Dict[str, Any], there: Dict[str, Any]) -> List[str]:
    """The fields of :data:`COMPARED` on which two ``machine`` entries differ, each as
    "field: there -> here"; empty when they agree. A manifest written before the entry
    existed (``there`` empty) differs in nothing that can be told."""
    if not there:
        return []
    return [f"{f}: {there.get(f)} -> {here.get(f)}" for f in COMPARED if here.get(f) != there.get(f)]


def caveat(moved: List[str]) -> str:
    """What a warning about records from another CPU says after naming them: how the CPUs
    differ (:func:`differences`) and what that means for the records."""
    return f"({'; '.join(moved)}); its records and this run's may differ in the last float bits (run/machine.py)"


__all__ = ["COMPARED", "SIMD_FLAGS", "caveat", "differences", "machine"]
