"""The CPU a stored bit-for-bit reference was recorded on: its model and vector extensions, which decide
how XLA's CPU code rounds (a few sums differ in the last bit between CPUs)."""

from __future__ import annotations

import os
import platform


def cpu_description() -> str:
    info = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    flags = info.split("flags")[1].split("\n")[0].split() if "flags" in info else []
    model = info.split("model name")[1].split("\n")[0].strip(" :\t") if "model name" in info else platform.machine()
    return f"{model}; " + " ".join(f for f in flags if f.startswith(("avx", "fma", "amx")))
