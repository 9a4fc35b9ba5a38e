"""The timeline of a stamped `train` log (experiments/stamp.py): where the process spent its time.

    python experiments/train_timeline.py LOG [LOG ...] > timeline.json

For each log, in seconds since its process started: the bar's creation (the stamp of its first update less the bar's
own elapsed time), its first update (the first line that counts an episode), the last episode (the first line whose
count reaches the total), the last stamped line and the process's wall time (the "wall ... s" line of /usr/bin/time);
then the tail (last episode to last line), the exit (last line to the wall) and the episodes per second between the
first update and the last episode. With JAX_LOG_COMPILES=1, also when the chunk's compile began and ended and how
long XLA says it took. A field the log does not show is left out.
"""

import json
import re
import sys

STAMP = re.compile(r"\s*(\d+\.\d+) (.*)")
BAR = re.compile(r"episodes:.*?\|\s*(\d+)/(\d+) \[(?:(\d+):)?(\d+):(\d+)")


def stamped(lines, d: dict):
    """The stamped lines of a log as (seconds, text), in order; sets ``d``'s "wall_s" (the "wall ... s" line of
    /usr/bin/time) and "last_line_s" on the way."""
    for line in lines:
        m = STAMP.match(line)
        if not m:
            w = re.search(r"wall ([\d.]+) s", line)
            if w:
                d["wall_s"] = float(w[1])
            continue
        d["last_line_s"] = float(m[1])
        yield float(m[1]), m[2]


def timeline(lines) -> dict:
    """The timeline of one log's lines (see the module's docstring)."""
    d = {}
    for t, rest in stamped(lines, d):
        if "Compiling jit(chunk)" in rest:
            d.setdefault("chunk_lowered_s", t)
        if "Finished XLA compilation of jit(chunk)" in rest:
            d["chunk_compiled_s"] = t
            d["chunk_xla_compile_s"] = float(re.search(r"in ([\d.]+) sec", rest)[1])
        b = BAR.search(rest)
        if not b:
            continue
        done, total = int(b[1]), int(b[2])
        d["episodes"] = total
        elapsed = int(b[3] or 0) * 3600 + int(b[4]) * 60 + int(b[5])
        if done > 0 and "first_update_s" not in d:
            d.update(first_update_s=t, first_update_episodes=done, bar_created_s=round(t - elapsed, 3))
        if done == total and "last_episode_s" not in d:
            d["last_episode_s"] = t
    if "last_episode_s" in d:
        d["tail_s"] = round(d["last_line_s"] - d["last_episode_s"], 3)
        span = d["last_episode_s"] - d["first_update_s"]
        if span > 0:
            d["episodes_per_s_after_first_update"] = round((d["episodes"] - d["first_update_episodes"]) / span, 2)
    if "wall_s" in d and "last_line_s" in d:
        d["exit_s"] = round(d["wall_s"] - d["last_line_s"], 3)
    return d


def main(paths) -> dict:
    out = {}
    for path in paths:
        with open(path) as f:
            out[path] = timeline(f.read().splitlines())
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:]), indent=1))
