import re, sys, json
out = {}
for path in sys.argv[1:]:
    txt = open(path).read().splitlines()
    d = {}
    for line in txt:
        m = re.match(r"\s*([\d.]+) (.*)", line)
        if not m:
            w = re.search(r"wall ([\d.]+) s", line)
            if w: d["wall_s"] = float(w[1])
            continue
        t, rest = float(m[1]), m[2]
        if "Compiling jit(chunk)" in rest: d.setdefault("chunk_lowered_s", t)
        if "Finished XLA compilation of jit(chunk)" in rest:
            d["chunk_compiled_s"] = t; d["chunk_compile_s"] = float(re.search(r"in ([\d.]+) sec", rest)[1])
        for name in ("init", "evaluate", "explore"):
            if f"Finished XLA compilation of jit({name})" in rest:
                d[f"{name}_compiled_s"] = t
        b = re.search(r"episodes:.*?\|\s*(\d+)/\d+ \[(\d+):(\d+)", rest)
        if b and int(b[1]) > 0 and "first_update_s" not in d:
            d["first_update_s"] = t; d["bar_created_s"] = round(t - (int(b[2]) * 60 + int(b[3])), 3)
        d["last_line_s"] = t
    out[path.split("/")[-1].removesuffix(".log")] = d
print(json.dumps(out, indent=1))
