"""experiments/stamp.py: each line of a command's merged output (split at \\n and at tqdm's \\r) stamped with the
seconds since it started, in order, and the command's exit status passed on."""

import os
import re
import subprocess
import sys

STAMP = os.path.join(os.path.dirname(__file__), os.pardir, "experiments", "stamp.py")


def test_lines_are_stamped_in_order_and_the_status_is_passed_on():
    child = "import sys, time; print('a', flush=True); time.sleep(0.3); sys.stderr.write('b\\rc\\n'); sys.exit(3)"
    done = subprocess.run([sys.executable, STAMP, sys.executable, "-c", child], capture_output=True, text=True)
    assert done.returncode == 3
    rows = [re.fullmatch(r"\s*(\d+\.\d{3}) (.*)", line) for line in done.stdout.splitlines()]
    assert all(rows), done.stdout
    assert [r[2] for r in rows] == ["a", "b", "c"]  # stderr merged, \r a line break
    times = [float(r[1]) for r in rows]
    assert times == sorted(times) and times[1] - times[0] >= 0.25  # b came after the child's sleep
