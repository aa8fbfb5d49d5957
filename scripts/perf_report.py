"""Writes docs/PERFORMANCE.md (to stdout) from criterion's estimates, the Python
peer's results and `priostack bench` JSON. Called by scripts/perf.sh."""

import argparse
import json
import statistics
import os
import platform
import re
import subprocess
from pathlib import Path


def median_ns(root, *parts):
    p = Path(root, *parts, "new", "estimates.json")
    if not p.is_file():
        return None
    return json.loads(p.read_text())["median"]["point_estimate"]


def measured(root, *groups):
    """When the criterion estimates of `groups` were written (newest file), for
    the reader to tell this run's figures from older ones."""
    times = [f.stat().st_mtime for g in groups for f in Path(root, g).rglob("new/estimates.json")]
    if not times:
        return ""
    import datetime
    t = datetime.datetime.fromtimestamp(max(times), datetime.timezone.utc)
    return f"Criterion estimates written {t:%Y-%m-%d %H:%M} UTC.\n"


def fmt(ns):
    if ns is None:
        return "–"
    if ns >= 1e6:
        return f"{ns / 1e6:.2f} ms"
    if ns >= 1e3:
        return f"{ns / 1e3:.2f} µs"
    return f"{ns:.0f} ns"


def ratio(a, b):
    return "–" if a is None or b is None or b == 0 else f"{a / b:.1f}×"


def verdict(ok):
    return "met" if ok else "**missed**"


def machine():
    model = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    rustc = subprocess.run(["rustc", "--version"], capture_output=True, text=True).stdout.strip()
    return f"{os.cpu_count()} CPUs (`nproc`), {model}; {platform.system()} {platform.release()}; {rustc}"


def previous_sections(text):
    """The `## ` sections of a previous report (heading -> lines) and its
    target rows (target -> (measured, verdict))."""
    sections, cur = {}, None
    for line in text.splitlines():
        if line.startswith("## "):
            cur = line[3:].strip()
            sections[cur] = []
        elif cur is not None:
            sections[cur].append(line)
    rows = {}
    for line in sections.get("Targets", []):
        cells = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] not in ("target", "---"):
            rows[cells[0]] = (cells[1], cells[2])
    return sections, rows


def trimmed(lines):
    """A section's lines without blank ones at either end (they would pile
    up, one more each time a section is kept)."""
    body = list(lines)
    while body and not body[0].strip():
        body.pop(0)
    while body and not body[-1].strip():
        body.pop()
    return body


def section_key(heading):
    # "Kinematics (`cargo bench ...`)" -> "Kinematics"
    return heading.split(" (", 1)[0].strip()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--criterion", required=True)
    ap.add_argument("--peers")
    ap.add_argument("--bench")
    ap.add_argument("--engine-log")
    ap.add_argument("--isolation", help="folder with `priostack bench` JSONs iso-{none,process}-ROUND.json")
    ap.add_argument("--run", help="`priostack run --json` of the 60 s run against sim-robot")
    ap.add_argument("--run-load", help="/proc/loadavg read just before the run")
    ap.add_argument("--keep", help="previous PERFORMANCE.md: sections without input in this run are kept from it")
    ap.add_argument("--keep-date", default="an earlier run", help="when the kept sections were measured")
    ap.add_argument("--date", default="", help="date of this run")
    a = ap.parse_args()
    c = a.criterion
    load = lambda f: json.loads(Path(f).read_text()) if f and Path(f).is_file() else None
    peers = load(a.peers)
    bench = load(a.bench)
    run = load(a.run)
    old = previous_sections(Path(a.keep).read_text()) if a.keep and Path(a.keep).is_file() else ({}, {})
    clouds = {}
    if a.engine_log and Path(a.engine_log).is_file():
        for m in re.finditer(r"tof cloud: (\d+) zones, (\d+) points", Path(a.engine_log).read_text()):
            clouds[int(m.group(1))] = int(m.group(2))

    o = []
    w = o.append
    old_sections, old_targets = old
    kept = []
    targets = []

    def keep(heading, target_names):
        """Copy a section (and its target rows) of the previous report."""
        key = section_key(heading)
        prev = next((v for k, v in old_sections.items() if section_key(k) == key), None)
        w(f"## {heading}\n")
        if prev is None:
            w("Not measured in this run.\n")
            return
        # A section kept once already keeps its original note and date.
        again = any(x.startswith("*Kept from the previous report") for x in prev)
        if not again:
            w(f"*Kept from the previous report ({a.keep_date}): not re-measured in this run.*")
        o.extend(trimmed(prev))
        w("")
        kept.append(key)
        for name in target_names:
            if name in old_targets:
                val, ok = old_targets[name]
                targets.append((name, val if again else f"{val} ({a.keep_date})", ok == "met"))

    w("# Performance\n")
    w("Generated by `bash scripts/perf.sh` (about 15 minutes; `PERF_PARTS=\"transports run\" bash scripts/perf.sh` "
      "re-measures only some parts and keeps the others from the previous report, saying so in each kept section) "
      "from criterion medians (`target/criterion/*/new/estimates.json`), the Python peer of `benches/peers/`, "
      "`priostack bench` and a 60 s `priostack run` against `priostack sim-robot`. Do not edit by hand.\n")
    w(f"Machine: {machine()}. The machine is shared with other jobs, so figures carry a few tens of percent of noise; "
      "every ratio is measured within one run." + (f" This run: {a.date}." if a.date else "") + "\n")

    fk = median_ns(c, "kinematics", "fk_all_frames")
    ee = median_ns(c, "kinematics", "fk_ee_jacobian")
    if ee is None:
        keep("Kinematics (`cargo bench -p priostack-engine --bench kinematics`)", ["FK + EE Jacobian ≤ 1 µs"])
    else:
        w("## Kinematics (`cargo bench -p priostack-engine --bench kinematics`)\n")
        w(measured(c, "kinematics"))
        p12 = median_ns(c, "kinematics", "fk_ee_12_point_jacobians")
        naive = median_ns(c, "kinematics", "naive_dh_ee_jacobian")
        w("| what | priostack | baseline | baseline / priostack |\n|---|---|---|---|")
        w(f"| FK, all 11 link frames | {fmt(fk)} | | |")
        w(f"| FK + TCP position Jacobian | {fmt(ee)} | naive nalgebra DH product + heap Jacobian: {fmt(naive)} | {ratio(naive, ee)} |")
        w(f"| FK + TCP Jacobian + 12 point Jacobians | {fmt(p12)} | | |\n")
        targets.append(("FK + EE Jacobian ≤ 1 µs", fmt(ee), ee <= 1000))

    comp = median_ns(c, "paper_3_tasks_7dof", "priostack_composer")
    if comp is None:
        keep("Composition (`--bench compose`)", ["composition ≤ tasks × one level"])
    else:
        w("## Composition (`--bench compose`)\n")
        w(measured(c, "paper_3_tasks_7dof", "sweep_tasks_x_dof"))
        chain = median_ns(c, "paper_3_tasks_7dof", "nalgebra_svd_chain")
        w("| what | priostack | baseline | baseline / priostack |\n|---|---|---|---|")
        w(f"| paper's 3 tasks (2+3+2 rows), 7 DoF | {fmt(comp)} | nalgebra SVD pseudo-inverse chain (same q̇): {fmt(chain)} | {ratio(chain, comp)} |\n")
        w("Sweep, 2 rows per task: median time; in brackets the time divided by (tasks × time of one task).\n")
        w("| tasks | 7 DoF | 14 DoF | 30 DoF |\n|---|---|---|---|")
        worst_growth = 0.0
        sweep = {}
        for dof in (7, 14, 30):
            for k in range(1, 11):
                sweep[dof, k] = median_ns(c, "sweep_tasks_x_dof", f"{dof}dof_2rows_per_task", str(k))
        for k in range(1, 11):
            cells = []
            for dof in (7, 14, 30):
                t, t1 = sweep[dof, k], sweep[dof, 1]
                if t is None or t1 is None:
                    cells.append("–")
                    continue
                g = t / (k * t1)
                worst_growth = max(worst_growth, g)
                cells.append(f"{fmt(t)} ({g:.2f})")
            w(f"| {k} | " + " | ".join(cells) + " |")
        # Least-squares slope of t(k) through the origin, per level, over t(1):
        # robust to single noisy samples (the bracketed ratios scatter both ways).
        slopes = []
        for dof in (7, 14, 30):
            ts = [(k, sweep[dof, k]) for k in range(1, 11) if sweep[dof, k] is not None]
            if ts and sweep[dof, 1]:
                slope = sum(k * t for k, t in ts) / sum(k * k for k, _ in ts)
                slopes.append((dof, slope / sweep[dof, 1]))
        w("\nFitted cost per added level / cost of one level: "
          + ", ".join(f"{d} DoF {r:.2f}" for d, r in slopes) + f" (largest single ratio {worst_growth:.2f}).\n")
        worst_slope = max((r for _, r in slopes), default=float("nan"))
        targets.append(("composition ≤ tasks × one level", f"fitted {worst_slope:.2f} × one level per level",
                        worst_slope <= 1.05))

    if median_ns(c, "skin_contacts", "1196") is None:
        keep("Perception (`--bench perception`)", ["DBSCAN on 512 points ≤ 50 µs", "10× taxels or points ≤ 12× time"])
    else:
        w("## Perception (`--bench perception`)\n")
        w(measured(c, "skin_contacts", "tof_obstacles", "dbscan"))
        w("Skin: the shipped 1196-taxel Panda skin, replicated 10× and 100× with the same contacts per copy. "
          "ToF: the shipped ring (8 sensors × 64 zones), repeated in rings along the arm (same view per sensor).\n")
        w("| input | size | median | vs 10× smaller |\n|---|---|---|---|")
        worst_scale = 0.0
        prev = None
        for n in (1196, 11960, 119600):
            t = median_ns(c, "skin_contacts", str(n))
            r = ratio(t, prev) if prev else ""
            if prev and t:
                worst_scale = max(worst_scale, t / prev)
            w(f"| skin → contacts | {n} taxels | {fmt(t)} | {r} |")
            prev = t
        prev = None
        for n in (512, 5120, 50176):
            t = median_ns(c, "tof_obstacles", str(n))
            pts = f", {clouds[n]} points kept" if n in clouds else ""
            r = ratio(t, prev) if prev else ""
            if prev and t:
                worst_scale = max(worst_scale, t / prev)
            w(f"| ToF → obstacles | {n} zones{pts} | {fmt(t)} | {r} |")
            prev = t
        prev = None
        for n in (512, 5120, 50176):
            t = median_ns(c, "dbscan", "grid", str(n))
            r = ratio(t, prev) if prev else ""
            w(f"| DBSCAN (grid) alone | cloud of {n} zones | {fmt(t)} | {r} |")
            prev = t
        g512 = median_ns(c, "dbscan", "grid", "512")
        b512 = median_ns(c, "dbscan", "brute_force", "512")
        w(f"\nDBSCAN at 512 zones: grid {fmt(g512)}, brute-force O(n²) (same labels) {fmt(b512)}: brute / grid = {ratio(b512, g512)}.\n")
        targets.append(("DBSCAN on 512 points ≤ 50 µs", fmt(g512), g512 is not None and g512 <= 50e3))
        targets.append(("10× taxels or points ≤ 12× time", f"worst step {worst_scale:.1f}×", worst_scale <= 12))

    cyc = median_ns(c, "cycle", "proxy_tact")
    if cyc is None or bench is None:
        keep("Whole cycle (`cargo bench -p priostack-sim --bench cycle`, `priostack bench`)",
             ["whole cycle median ≤ 15 µs", "whole cycle p99.9 ≤ 50 µs", "0 allocations per cycle"])
    else:
        w("## Whole cycle (`cargo bench -p priostack-sim --bench cycle`, `priostack bench`)\n")
        w(measured(c, "cycle"))
        tact = median_ns(c, "cycle", "tact")
        w(f"Criterion, lockstep with the simulator, controller half only: Proxy-Tact {fmt(cyc)}, Tact {fmt(tact)} (median).\n")
        cu = bench["cycle_us"]
        w(f"`priostack bench configs/stacks/proxy_tact.toml --seconds 30` (release, {bench['cycles']} cycles, "
          f"perception on new frames only; allocations counted: {bench.get('allocations_counted', '?')}):\n")
        w("| p50 | p99 | p99.9 | max | allocations / cycle | rate | headroom (period / p99.9) |\n|---|---|---|---|---|---|---|")
        w(f"| {cu['p50']:.2f} µs | {cu['p99']:.2f} µs | {cu['p999']:.2f} µs | {cu['max']:.1f} µs | "
          f"{bench['allocations_per_cycle']} | {bench['rate_hz']:.0f} Hz | {bench['headroom']:.0f}× |\n")
        w("Stages (median per cycle, µs): " + ", ".join(f"{k} {v:.2f}" for k, v in bench["stages_us"].items())
          + f"; perception on a cycle with a new frame: {bench['perception_on_new_frame_us']['p50']:.2f} µs.\n")
        targets.append(("whole cycle median ≤ 15 µs", f"{cu['p50']:.2f} µs", cu["p50"] <= 15))
        targets.append(("whole cycle p99.9 ≤ 50 µs", f"{cu['p999']:.2f} µs", cu["p999"] <= 50))
        targets.append(("0 allocations per cycle", str(bench["allocations_per_cycle"]), bench["allocations_per_cycle"] == 0))

    iso = {}
    if a.isolation:
        for f in sorted(Path(a.isolation).glob("iso-*-*.json")):
            variant = f.stem.split("-")[1]
            iso.setdefault(variant, []).append(json.loads(f.read_text()))
    heading = "Isolation (`priostack bench`, in process and `isolation = \"process\"`)"
    if not iso.get("none") or not iso.get("process"):
        keep(heading, ["isolated paper stack: p99 ≤ 100 µs", "isolated paper stack: 0 allocations per cycle"])
    else:
        w(f"## {heading}\n")
        rounds = min(len(iso["none"]), len(iso["process"]))
        w(f"`configs/stacks/proxy_tact.toml` in process, with only its `avoid` task isolated, and "
          f"`configs/stacks/proxy_tact_isolated.toml` (all three tasks, "
          f"each in its own `priostack-plugin-host` process; same commands bit for bit), `priostack bench --seconds 10`, "
          f"release, {rounds} alternating rounds; each figure is the median over the rounds of that round's percentile. "
          "Allocations are the controller process's (the hosts' own are theirs).\n")
        med = lambda xs: statistics.median(xs)
        stats = {}
        variants = [v for v in ("none", "one", "process") if iso.get(v)]
        for variant in variants:
            runs = iso[variant]
            stats[variant] = {k: med([r["cycle_us"][k] for r in runs]) for k in ("p50", "p99", "p999", "max")}
            stats[variant]["alloc"] = max(r["allocations_per_cycle"] for r in runs)
            stats[variant]["tasks"] = med([r["stages_us"].get("tasks", float("nan")) for r in runs])
        w("| isolation | p50 | p99 | p99.9 | max | tasks stage (median) | allocations / cycle |\n|---|---|---|---|---|---|---|")
        labels = {"none": "none (in process)", "one": "`avoid` only (1 host)", "process": "process (3 hosts)"}
        for variant in variants:
            label = labels[variant]
            x = stats[variant]
            w(f"| {label} | {x['p50']:.2f} µs | {x['p99']:.2f} µs | {x['p999']:.2f} µs | {x['max']:.1f} µs | "
              f"{x['tasks']:.2f} µs | {x['alloc']} |")
        n, p = stats["none"], stats["process"]
        if "one" in stats:
            o1 = stats["one"]
            w(f"\nOne isolated task (`avoid`) / in process: p50 {o1['p50'] / n['p50']:.1f}×, p99 {o1['p99'] / n['p99']:.1f}×; "
              f"added at the median {o1['p50'] - n['p50']:.1f} µs, at p99 {o1['p99'] - n['p99']:.1f} µs.")
        w(f"\nWhole stack isolated / in process: p50 {p['p50'] / n['p50']:.1f}×, p99 {p['p99'] / n['p99']:.1f}×, "
          f"tasks stage {p['tasks'] / n['tasks']:.1f}×; added per cycle at the median: {p['p50'] - n['p50']:.1f} µs, "
          f"at p99 {p['p99'] - n['p99']:.1f} µs, for 3 isolated tasks. Each request wakes a host process blocked "
          "on an iceoryx2 event; the hosts run in parallel with each other and with the in-process tasks only as far "
          f"as the machine has cores ({os.cpu_count()} here, shared by the controller and three hosts). "
          "The allocations are iceoryx2 0.10's: every `Publisher::loan_slice` allocates one small shared-state "
          "block (`ChunkMutSharedState::new`, 104 bytes), one per isolated task's request; the rest of the controller "
          "allocates nothing per cycle.\n")
        targets.append(("isolated paper stack: p99 ≤ 100 µs", f"{p['p99']:.1f} µs", p["p99"] <= 100))
        targets.append(("isolated paper stack: 0 allocations per cycle", str(p["alloc"]), p["alloc"] == 0))

    iox = {f: median_ns(c, "iceoryx2_input_path", f) for f in
           ("priostack_publish", "priostack_publish_with", "raw_iceoryx2", "raw_iceoryx2_latest")}
    zen = {f: median_ns(c, "zenoh_input_path", f) for f in ("priostack_publish", "raw_zenoh")}
    if iox["raw_iceoryx2"] is None and zen["raw_zenoh"] is None:
        keep("Transports (`cargo bench -p priostack-iceoryx2 --bench input_path`, `-p priostack-zenoh`)",
             ["iceoryx2 input path ≤ 1.2× raw iceoryx2", "zenoh input path ≤ 1.1× raw zenoh"])
    else:
        w("## Transports (`cargo bench -p priostack-iceoryx2 --bench input_path`, `-p priostack-zenoh`)\n")
        w(measured(c, "iceoryx2_input_path", "zenoh_input_path"))
        w("One tactile frame of 1196 taxels as the engine encodes it (2432 bytes), publish → taxels read on the "
          "receiving side, one round trip per iteration. priostack: `Publisher::publish` (the encoded frame; "
          "`publish_with`: encoded by `Stamper` straight into the transport's buffer) → `InputPort::poll()` + "
          "`sample()`, as the cycle does. Raw iceoryx2: `loan_slice_uninit` + copy of the same bytes + `send` → "
          "`receive` + read (same service settings, one process, one thread); `raw_iceoryx2_latest` also drains "
          "the queue to the newest sample, as the port must (one more, empty, `receive`). Raw zenoh: `put` of the "
          "same bytes (same QoS) → subscriber callback reads the payload; two peer sessions over loopback TCP.\n")
        w("Criterion measures one function after the other, so load from other jobs can favour either; the bench "
          "therefore also runs all variants in interleaved blocks (`<criterion>/<group>/interleaved.json`). "
          "The targets are judged on the interleaved ratio.\n")
        ii = load(str(Path(c, "iceoryx2_input_path", "interleaved.json"))) or {"median_ns": {}}
        zi = load(str(Path(c, "zenoh_input_path", "interleaved.json"))) or {"median_ns": {}}
        w("| path | criterion median | baseline (criterion median) | ratio | interleaved ratio | target |\n"
          "|---|---|---|---|---|---|")

        def row(label, d, inter, ours, base, target):
            io, ib = inter["median_ns"].get(ours), inter["median_ns"].get(base)
            ir = io / ib if io and ib else None
            cr = f"{d[ours] / d[base]:.2f}×" if d[ours] and d[base] else "–"
            w(f"| {label} | {fmt(d[ours])} | `{base}` {fmt(d[base])} | {cr} | "
              f"{'–' if ir is None else f'{ir:.2f}×'} ({fmt(io)} / {fmt(ib)}) | ≤ {target}× |")
            return ir if ir is not None else (d[ours] / d[base] if d[ours] and d[base] else None)

        r_iox = row("iceoryx2, `publish`", iox, ii, "priostack_publish", "raw_iceoryx2", 1.2)
        row("iceoryx2, `publish_with`", iox, ii, "priostack_publish_with", "raw_iceoryx2", 1.2)
        r_latest = row("iceoryx2, `publish`", iox, ii, "priostack_publish", "raw_iceoryx2_latest", 1.2)
        r_zen = row("zenoh, `publish`", zen, zi, "priostack_publish", "raw_zenoh", 1.1)
        w("")
        li, lo = ii["median_ns"].get("raw_iceoryx2_latest"), ii["median_ns"].get("raw_iceoryx2")
        if li and lo:
            w(f"What bounds the iceoryx2 ratio: priostack's `Iox2Subscriber::poll` takes everything queued and keeps "
              f"the newest (the cycle must not act on a stale frame), so it calls `receive` until the queue is empty; "
              f"that empty `receive` (an iceoryx2 connection check and a mutex, in `raw_iceoryx2_latest` − "
              f"`raw_iceoryx2` = {fmt(li - lo)}) is most of the gap to a single `receive`. Against raw iceoryx2 "
              f"receiving the same way, priostack's path is {r_latest:.2f}×; the rest is the header checks "
              f"(`wire::decode` in `poll` and in `sample`) and the sequence bookkeeping. The publisher writes into an "
              f"uninitialised loan (no zero fill) with one copy, like the raw code. At 1 kHz with sensors at "
              f"15–20 Hz most cycles find the queue empty, so a raw subscriber pays that empty `receive` every cycle too.\n")
        if r_iox is not None:
            targets.append(("iceoryx2 input path ≤ 1.2× raw iceoryx2",
                            f"{r_iox:.2f}× ({r_latest:.2f}× vs raw draining to the newest)" if r_latest else f"{r_iox:.2f}×",
                            r_iox <= 1.2))
        if r_zen is not None:
            targets.append(("zenoh input path ≤ 1.1× raw zenoh", f"{r_zen:.2f}×", r_zen <= 1.1))

    if run is None:
        keep("`run` at 1 kHz against `sim-robot` (iceoryx2)", ["`run` 1 kHz, 60 s against sim-robot: deadline misses reported"])
    else:
        w("## `run` at 1 kHz against `sim-robot` (iceoryx2)\n")
        w(f"`priostack sim-robot --transport iceoryx2` in the background and `priostack run configs/stacks/proxy_tact.toml "
          f"--seconds 60 --json F` (release), two processes over iceoryx2 shared memory: {run['cycles']} cycles in "
          f"{run['wall_s']:.1f} s wall, status {run['status']}"
          + (", the task reported done" if run.get("done") else "") + "."
          + (f" Load average (1, 5, 15 min) when it started: {' '.join(Path(a.run_load).read_text().split()[:3])} "
             f"on {os.cpu_count()} CPUs (other jobs on the machine share the cores with both processes)."
             if a.run_load and Path(a.run_load).is_file() else "") + "\n")
        cu = run["cycle_us"]
        rate = run["cycles"] / run["wall_s"] if run["wall_s"] else float("nan")
        w("| cycles | achieved rate | cycle time p50 | p99 | max | deadline misses (started > 1 period late) | stale cycles | refused samples |\n"
          "|---|---|---|---|---|---|---|---|")
        f = run.get("faults", {})
        w(f"| {run['cycles']} | {rate:.1f} Hz | {cu['p50']:.1f} µs | {cu['p99']:.1f} µs | {cu['max']:.1f} µs | "
          f"{run['deadline_misses']} | {f.get('stale_cycles', '–')} | {f.get('rejected_samples', '–')} |\n")
        w("Cycle time is the controller's work per cycle (poll inputs, step, publish the command), not the wait. "
          "Pacing: `Pacer::wait` (core/engine/src/cycle/timing.rs) sleeps until 200 µs before the period starts and "
          "spins the rest (`Instant::now` in a `spin_loop`), so a coarse timer wake-up (tens of µs late) does not make "
          "the cycle late; a cycle that starts more than one period late is counted as a deadline miss and the "
          "schedule restarts from then, without catch-up bursts.\n")
        targets.append(("`run` 1 kHz, 60 s against sim-robot: deadline misses reported",
                        f"{run['deadline_misses']} misses in {run['cycles']} cycles", True))

    if peers is None:
        keep("Python peer (`bash benches/peers/run.sh`)",
             ["≥ 100× the Python peer, whole cycle", "identical q̇ and labels"])
    else:
        w("## Python peer (`bash benches/peers/run.sh`)\n")
        v = peers["versions"]
        w(f"The same control law in Python (pinocchio {v['pinocchio']}, numpy {v['numpy']}, scikit-learn {v['sklearn']}), "
          f"replaying {peers['cycles']} recorded lockstep cycles ({peers['skin_frames']} skin and {peers['tof_frames']} ToF frames) "
          "with the same inputs. Rust times are the runtime's own stage timers in the same recorded run (release).\n")
        w("| stage | Rust | Python | Python / Rust |\n|---|---|---|---|")
        for st in peers["stages"]:
            r, pt = st["rust_us"], st["python_us"]
            w(f"| {st['stage']} (median) | {r:.2f} µs | {pt:.1f} µs | {pt / r if r else float('nan'):.0f}× |")
        wc = peers["whole_cycle"]
        w(f"| cycle (mean) | {wc['rust_mean_us']:.2f} µs | {wc['python_mean_us']:.1f} µs | {wc['python_mean_us'] / wc['rust_mean_us']:.0f}× |")
        w(f"| cycle (p99.9) | {wc['rust_p999_us']:.2f} µs | {wc['python_p999_us']:.1f} µs | {wc['python_p999_us'] / wc['rust_p999_us']:.0f}× |\n")
        w(f"scikit-learn DBSCAN alone: {peers['dbscan_python_us']:.0f} µs per ToF frame (median). "
          f"Same outputs: largest relative q̇ difference {peers['max_rel_qdot_diff']:.1e} (limit 1e-9), "
          f"DBSCAN labels different in {peers['label_mismatch_frames']} of {peers['tof_frames']} frames, "
          f"largest contact difference {peers['max_contact_diff']:.1e}.\n")
        med = next(st for st in peers["stages"] if st["stage"] == "cycle")
        rm = med["python_us"] / med["rust_us"]
        rmean = wc["python_mean_us"] / wc["rust_mean_us"]
        targets.append(("≥ 100× the Python peer, whole cycle", f"median {rm:.0f}×, mean {rmean:.0f}×", rm >= 100 and peers["identical"]))
        targets.append(("identical q̇ and labels", "yes" if peers["identical"] else "no", peers["identical"]))

    # Sections measured by their own scripts (remote changes, the MuJoCo
    # plant, the Foxglove view: each names its script in its heading) are
    # not this generator's: they are carried over as they are.
    written = {section_key(line[3:]) for line in o if line.startswith("## ")}
    for heading, body in old_sections.items():
        if heading == "Targets" or section_key(heading) in written:
            continue
        w(f"## {heading}\n")
        o.extend(trimmed(body))
        w("")

    w("## Targets\n")
    if kept:
        w(f"Rows marked ({a.keep_date}) come from the kept sections ({', '.join(kept)}).\n")
    w("| target | measured | |\n|---|---|---|")
    for name, val, ok in targets:
        w(f"| {name} | {val} | {verdict(ok)} |")
    w("")
    print("\n".join(o))


if __name__ == "__main__":
    main()
