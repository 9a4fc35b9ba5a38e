"""The CPU a stored bit-for-bit reference was recorded on: its model and vector extensions, which decide
how XLA's CPU code rounds (a few sums differ in the last bit between CPUs); and the rule the tests
with such references share."""

from __future__ import annotations

import os
import platform


def cpu_description() -> str:
    info = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    flags = info.split("flags")[1].split("\n")[0].split() if "flags" in info else []
    model = info.split("model name")[1].split("\n")[0].strip(" :\t") if "model name" in info else platform.machine()
    return f"{model}; " + " ".join(f for f in flags if f.startswith(("avx", "fma", "amx")))


def equals_a_reference(refs: dict, differences: dict) -> bool:
    """The rule of stored bit-for-bit references. ``refs``: {name: reference}, each with its ``"cpu"``
    where it was recorded off the first machine; ``differences``: {name: what of the run differs from
    that reference, "" if nothing}. A reference of this CPU must be equal (AssertionError otherwise).
    True if some reference is equal; False on a CPU of unrecorded rounding, where the caller checks
    that the first difference is rounding and skips."""
    here = cpu_description()
    for name, ref in refs.items():
        assert str(ref.get("cpu")) != here or not differences[name], \
            f"differs from {name}, recorded on this CPU: {differences[name]}"
    return not all(differences.values())
