"""Run a command with stdout and stderr merged; write each of its lines (split at \\n and at tqdm's \\r) to stdout
prefixed by the seconds since this process started it. Exits with the command's status.

    python experiments/stamp.py python -m rsprior_jax train ... > train.log
"""
import re
import subprocess
import sys
import time

start = time.perf_counter()
child = subprocess.Popen(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0)
pending = b""
while True:
    chunk = child.stdout.read1(65536) if hasattr(child.stdout, "read1") else child.stdout.read(4096)
    if not chunk:
        break
    pending += chunk
    *lines, pending = re.split(rb"[\r\n]", pending)
    now = time.perf_counter() - start
    for line in lines:
        if line.strip():
            sys.stdout.write(f"{now:9.3f} {line.decode(errors='replace')}\n")
    sys.stdout.flush()
if pending.strip():
    sys.stdout.write(f"{time.perf_counter() - start:9.3f} {pending.decode(errors='replace')}\n")
sys.exit(child.wait())
