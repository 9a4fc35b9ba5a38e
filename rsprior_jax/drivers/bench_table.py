"""The printed table of ``python -m rsprior_jax.bench`` (its report's sections, as ``bench.main`` returns them)."""

from __future__ import annotations


def table(report) -> str:
    """The bench report as the text table ``python -m rsprior_jax.bench`` prints."""
    dev, cfg = report["device"], report["config"]
    lines = [f"device: {dev['device_kind']} ({dev['platform']}) x{dev['device_count']}; host {dev['host_processor']}, "
             f"{dev['host_cpus']} CPUs; jax {report['versions']['jax']}, mujoco {report['versions']['mujoco']}",
             f"env {cfg['env']}: {cfg['n_beams']} beams, camera {cfg['camera_width']}x{cfg['camera_height']}, "
             f"{cfg['substeps']} substeps; scan length {cfg['scan_length']}, {cfg['repeats']} repeats",
             f"{'physics/step':<16}{'batch':>7}{'compile s':>11}{'steps/s':>13}{'min':>13}{'max':>13}{'x seq':>9}"]
    seq = report.get("sequential")
    if seq:
        r = seq["steps_per_s"]
        lines.append(f"{'sequential':<16}{1:>7}{'-':>11}{r['median']:>13,.1f}{r['min']:>13,.1f}{r['max']:>13,.1f}{1.0:>9.1f}")
    for res in report["env"]:
        if "error" in res:
            lines.append(f"{res['physics'] + '/' + res['step']:<16}{res['batch_size']:>7}  failed: {res['error']}")
            continue
        r = res["steps_per_s"]
        ratio = f"{res['speedup_vs_sequential']:>9.1f}" if res.get("speedup_vs_sequential") else f"{'-':>9}"
        lines.append(f"{res['physics'] + '/' + res['step']:<16}{res['batch_size']:>7}{res['compile_s']:>11.1f}"
                     f"{r['median']:>13,.1f}"
                     f"{r['min']:>13,.1f}{r['max']:>13,.1f}{ratio}")
    tr = report.get("train")
    if tr:
        pc = tr["preset_config"]
        lines += ["", f"training {pc['env']} ({pc['representation']}, {pc['num_seeds']} runs x {pc['num_envs']} envs, "
                  f"{pc['episodes']} episodes, env overrides {dict(pc['env_overrides']) or 'none'}): "
                  f"compile {tr['compile_s']:.1f} s, wall {tr['wall_s']:.1f} s incl. compile, "
                  f"amortised {tr['amortised_steps_per_s']:,.0f} env-steps/s ({tr['budget_steps_per_s']:,.0f} in "
                  f"the runs' budgets), steady median {tr['steady_steps_per_s']['median']:,.0f}, "
                  f"peak memory {tr['peak_bytes_in_use'] / 2**20 if tr['peak_bytes_in_use'] else float('nan'):,.0f} MiB"
                  + (f", x{tr['speedup_vs_sequential']:,.2f} sequential" if tr.get("speedup_vs_sequential") else "")
                  + ("" if tr["finished"] else " (stopped at the chunk limit before the episode budget)")]
    if report.get("runs"):
        lines.append(f"{'runs':>6}{'compile s':>11}{'wall s':>9}{'runs/s':>10}{'env-steps/s':>14}{'x seq.':>9}")
        for r in report["runs"]:
            ratio = f"{r['speedup_vs_sequential_runs']:>9,.2f}" if r.get("speedup_vs_sequential_runs") else f"{'-':>9}"
            lines.append(f"{r['num_runs']:>6}{r['compile_s']:>11.1f}{r['wall_s']:>9.1f}{r['runs_per_s']:>10.3f}"
                         f"{r['amortised_steps_per_s']:>14,.0f}{ratio}")
    sq = report.get("seq_train")
    if sq:
        lines.append(f"sequential training: {sq['amortised_steps_per_s']:,.1f} env-steps/s amortised "
                     f"(step {sq['step_s'] * 1e3:.1f} ms, State-Net update {sq['state_update_s']:.2f} s), "
                     f"estimated run wall {sq['estimated_run_wall_s']:,.0f} s")
    su = report.get("state_update")
    if su and "one_run" in su:
        lines.append(f"State-Net update ({su['state_update_steps']} steps, batch {su['state_batch_size']}): "
                     f"one run {su['one_run']['median_s']:.3f} s"
                     + (f", refresh of its {su['replay_transitions']:,} cached states "
                        f"{su['refresh']['median_s']:.3f} s "
                        f"(passes of {su['refresh_batch_size']})" if "refresh" in su else "")
                     + f"; {su['num_runs']} runs in turn {su['in_turn']['median_s']:.3f} s, "
                     f"at once {su['at_once']['median_s']:.3f} s "
                     f"(at once / in turn {su['at_once_over_in_turn']:.2f}"
                     + (f"; with per-run gates {su['at_once_batched_gates']['median_s']:.3f} s"
                        if "at_once_batched_gates" in su else "") + ")")
    if su:
        lines.append(f"{'mode':<10}{'runs':>6}{'compile s':>11}{'env-steps/s':>14}{'in budget/s':>13}{'x map':>7}"
                     f"{'chunks':>8}"
                     f"{'w/ update':>11}{'s/chunk w/':>12}{'s/chunk w/o':>13}{'repeats equal':>15}")
        for mode, m in su.get("modes", {}).items():
            t = m["trainings"][0]
            fmt = lambda v: f"{v:.3f}" if v is not None else "-"
            same = {True: "yes", False: "no"}.get(m.get("repeats_bit_identical"), "-")  # None: one training
            lines.append(f"{mode:<10}{m['num_runs']:>6}{m['compile_s']:>11.1f}"
                         f"{m['amortised_env_steps_per_s']['median']:>14,.0f}"
                         f"{m['budget_env_steps_per_s']['median']:>13,.0f}"
                         + (f"{m['speedup_vs_map']:>7.2f}" if "speedup_vs_map" in m else f"{'-':>7}")
                         + f"{t['chunks']:>8}{t['chunks_with_update']:>11}{fmt(t['chunk_with_update_median_s']):>12}"
                         f"{fmt(t['chunk_without_update_median_s']):>13}{same:>15}")
    pr = report.get("profile")
    if pr:
        for kind in ("without_update", "with_update"):
            k = pr.get(kind)
            if not k:
                lines.append(f"profile: no chunk {kind.replace('_', ' ')} within the budget")
                continue
            lines.append(f"profile, chunk {k['chunk']} {kind.replace('_', ' ')} ({k['chunk_s']:.3f} s; kernels of "
                         f"the {k['source']}, {k['total_ms']:,.1f} ms in all; trace {k['trace_dir']}):")
            for r in k["top"]:
                lines.append(f"  {r['total_ms']:>10,.2f} ms {r['share']:>6.1%} x{r['count']:<6} {r['name']}"
                             + ("  (contains its body)" if r["container"] else "")
                             + (f"  {r['op']}" if r["op"] else ""))
                named = [h for h in r.get("hlo_ops", []) if h["hlo_op"] != r["name"]]  # not the kernel itself
                for h in named:  # the instructions behind the kernel (an op-less library kernel's, a copy's)
                    lines.append(f"      {h['total_ms']:>10,.2f} ms x{h['count']:<6} {h['hlo_op']}"
                                 + (f" = {h['hlo']}" if h["hlo"] else "") + (f"  {h['op']}" if h["op"] else ""))
    return "\n".join(lines)
