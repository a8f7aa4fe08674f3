"""A whole `jfmaps match` from the shell against pyfmaps' script, in fresh processes: wall
and CPU seconds, peak memory, and where jfmaps' seconds and megabytes go.

Parts:

- ``whole``: per pair, ``repeats`` rounds, the order of the three runs alternating:
  `jfmaps match SRC TGT --out m.txt --json` with an empty cache folder (``cold``: no
  basis, no compiled program), the same call again (``warm``: JAX's persistent
  compilation cache and the basis cache filled), and pyfmaps 1.3.1's documented recipe
  in a process of its own (`pyfmaps_recipe.py`: it reads the meshes itself, no cache).
  Wall seconds around each process, its CPU seconds and peak RSS from ``os.wait4``; the
  stage table of the warm calls from their ``--json`` report (load, basis, device program)
  and the rest of the wall time (interpreter start-up and imports, before the mesh read).
- ``imports``: the wall seconds of ``python -c "import X"`` for jax, scipy.sparse and
  `jfmaps.cli.main` (fresh processes, median), and the self time of the slowest modules
  under ``python -X importtime -c "import jfmaps.cli.main"``.
- ``program``: where a warm call's device seconds go, in fresh processes (caches filled
  by a first one), by two paths alternating: the imports, the host preparation, then
  `match_pair`'s stages one by one as JAX's ahead-of-time API runs them: tracing (Python)
  and lowering (to StableHLO) as `jax.jit` does, or reading the exported program back
  (`jfmaps.matching.exported`, what `jfmaps match` does) and lowering the call to it; the
  compilation (a load from the persistent cache) and the first and second runs of the
  compiled program; and the resident memory after each stage (``VmRSS``), the peak
  (``VmHWM``) and the compiled program's temporaries (XLA's memory analysis); medians
  (written to ``end_to_end_program.json``).
- ``compile``: what a cold call's compilation costs and what XLA's CPU options trade
  against it: in fresh processes (no persistent cache), the default program lowered, then
  compiled with each option set of `COMPILE_OPTIONS` (``compiler_options``), the compile
  seconds and the median of 3 runs, and whether its point map equals the default options'
  bit for bit; the option sets alternate; medians (``end_to_end_compile.json``).
- ``memory``: the default match of the first pair in this process, then its resident
  pages by mapping (``/proc/self/smaps``: jaxlib's shared library, other libraries,
  anonymous memory and the heap), the peak (``VmHWM``), and the default program's
  buffers by XLA's memory analysis (temporaries, arguments, outputs).
- ``exit``: what the interpreter's start and exit cost a warm call: `jfmaps match`
  (caches filled by a first call) in fresh processes as it runs (``frozen``:
  `jfmaps.cli.main.console_main` freezes the objects at exit, the last collections skipped) and with
  that undone (``collected``: the freeze unregistered after `main` returns), alternating;
  the wall seconds, CPU seconds, the seconds from the launch of the measuring parent (a
  tiny interpreter that starts the call) to the first stage (the first call of
  `jfmaps.mesh.io.load_mesh`: interpreter, imports, parser, JAX's set-up) and from the
  return of `console_main` to the measuring parent's end (the exit); medians
  (``end_to_end_exit.json``).
- ``prefetch``: what loading the device program in a thread while the meshes are prepared
  gains a warm call (`jfmaps.matching.exported.prefetch_program`): `jfmaps match` (caches
  filled by a first call) in fresh processes with the hint file of its recipe and sizes
  (``prefetched``) and with the hint files removed before the call (``unhinted``: the
  program loaded after the preparation, as before), alternating (a prefetched call that
  rewrites its hint, having run another program than hinted, stops the run); the wall and
  CPU seconds and the calls' own ``basis_s`` and ``match_s``; medians
  (``end_to_end_prefetch.json``).
- ``dense``: the dense pair, faust_a tr_reg_086-tr_reg_089 subdivided twice (93,321 and
  91,587 vertices, trimesh's midpoint subdivision, OFF files): `jfmaps match` in fresh
  processes, a first call with empty caches (cold), then ``repeats`` calls with JAX's
  compilation cache and the exported programs filled and the basis cache emptied before
  each (the setting of issue 32: the basis not cached, the compilation cache warm); wall,
  CPU, peak RSS, the calls' own stage seconds, and whether every call wrote the same map;
  medians (``end_to_end_dense.json``).

    python bench/bench_end_to_end.py [--part whole,imports,memory] [--repeats 5]
        [--json bench/results/end_to_end.json]
    python bench/bench_end_to_end.py --part program,compile,exit,prefetch,dense --repeats 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import add_json_flag, measured, shared_root, write_results

HERE = Path(__file__).resolve().parent
# (set, source, target): a held-out FAUST_a pair (anisotropic remeshing, 5.7k vertices) and a FAUST 5k pair
PAIRS = (("faust_a", "tr_reg_086", "tr_reg_089"), ("faust_5k", "tr_reg_080", "tr_reg_085"))


def part_whole(root: Path, repeats: int) -> dict:
    import json

    rows = []
    for set_name, a, b in PAIRS:
        src, tgt = (root / "bench" / set_name / f"{x}.off" for x in (a, b))
        runs: dict[str, list[dict]] = {"cold": [], "warm": [], "pyfmaps": []}
        stages = []
        for i in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                env = dict(os.environ, JFMAPS_CACHE_DIR=tmp + "/cache")
                jf = [sys.executable, "-m", "jfmaps.cli", "match", str(src), str(tgt), "--out", "m.txt", "--json"]
                py = [sys.executable, str(HERE / "pyfmaps_recipe.py"), str(src), str(tgt), "p.txt"]

                def jfmaps_pair():
                    runs["cold"].append(measured(jf, env, tmp))
                    warm = measured(jf, env, tmp)
                    runs["warm"].append(warm)
                    stages.append({**json.loads(warm["stdout"]), "wall_s": warm["wall_s"]})

                order = [jfmaps_pair, lambda: runs["pyfmaps"].append(measured(py, None, tmp))]
                for step in order if i % 2 == 0 else order[::-1]:
                    step()
        med = {
            k: {m: statistics.median(r[m] for r in v) for m in ("wall_s", "cpu_s", "peak_mib")} for k, v in runs.items()
        }
        stage = {
            k: statistics.median(s[k] for s in stages) for k in ("load_s", "basis_s", "match_s", "total_s", "wall_s")
        }
        stage["startup_s"] = statistics.median(s["wall_s"] - s["total_s"] for s in stages)
        rows.append(
            {"set": set_name, "pair": f"{a}-{b}", "n": stages[0]["n_src"], **{k: med[k] for k in med}, "stages": stage}
        )
        print(
            f"{set_name} {a}-{b}: wall cold {med['cold']['wall_s']:.2f} / warm {med['warm']['wall_s']:.2f} / "
            f"pyfmaps {med['pyfmaps']['wall_s']:.2f} s; peak {med['warm']['peak_mib']:.0f} / "
            f"{med['pyfmaps']['peak_mib']:.0f} MiB; stages {stage}",
            flush=True,
        )
    return {"repeats": repeats, "pairs": rows}


def part_imports(repeats: int) -> dict:
    out = {}
    for module in ("numpy", "scipy.sparse", "jax", "jfmaps.cli.main"):
        walls = [measured([sys.executable, "-c", f"import {module}"])["wall_s"] for _ in range(repeats)]
        out[module] = statistics.median(walls)
        print(f"import {module}: {out[module]:.3f} s", flush=True)
    r = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import jfmaps.cli.main"], capture_output=True, text=True, check=True
    )
    self_us = []
    for line in r.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            own, _, name = line[len("import time:") :].split("|")
            if own.strip().isdigit():
                self_us.append((int(own), name.strip()))
    slowest = [{"module": n, "self_s": us / 1e6} for us, n in sorted(self_us, reverse=True)[:10]]
    for s in slowest:
        print(f"  {s['module']}: {s['self_s']:.3f} s self", flush=True)
    return {"import_s": out, "slowest_self": slowest}


# `match_pair` stage by stage in a fresh process (argv: source, target, path; JFMAPS_CACHE_DIR
# set): one JSON line, the seconds of the stages of `PROGRAM_STAGES` in order. Path ``jit``:
# traced and lowered as `jax.jit` does; ``exported``: read back from the folder of exported
# programs (`jfmaps.matching.exported`, as `jfmaps match` does), its call lowered; ``fill``
# writes that folder's program first.
PROGRAM_PROBE = """
import json, sys, time
def rss():  # resident MiB now (VmRSS) and at the peak so far (VmHWM)
    status = dict(l.split(":", 1) for l in open("/proc/self/status").read().splitlines() if ":" in l)
    return [int(status[k].split()[0]) / 1024 for k in ("VmRSS", "VmHWM")]
t, mib = [time.perf_counter()], [rss()]
def stage():
    t.append(time.perf_counter())
    mib.append(rss())
import jax
import jax.numpy as jnp
from jfmaps.cli.common import program_cache, setup_jax
from jfmaps import MatchConfig, load_mesh
from jfmaps.matching import exported
from jfmaps.matching.config import DEFAULT_WEIGHTS
from jfmaps.matching.program import host_pair_is_far, match_pair
from jfmaps.matching.shape import pad_pair, prepare_pair
from jfmaps.spectral.eigensolve import default_cache_dir
setup_jax()
stage()
m1, m2 = load_mesh(sys.argv[1]), load_mesh(sys.argv[2])
s1, s2, cfg = prepare_pair(m1, m2, MatchConfig(), cache_dir=default_cache_dir() / "bases")
far = host_pair_is_far(s1.basis, s2.basis, cfg)  # as jfmaps match: one branch compiled,
s1, s2 = pad_pair(s1, s2)  # on the pair padded to its size grid
args = (s1, s2, DEFAULT_WEIGHTS, None)
stage()
if sys.argv[3] == "fill":
    exported.exported_match_pair(s1, s2, cfg, DEFAULT_WEIGHTS, None, program_cache(), far)
    raise SystemExit
if sys.argv[3] == "jit":
    program = match_pair.trace(s1, s2, cfg, DEFAULT_WEIGHTS, None, far)
    call = program.lower
else:
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    args = [jnp.asarray(x) for x in leaves]
    key = exported.program_key(cfg, args, in_tree, far)
    program = exported.read_program(exported.program_file(program_cache(), key), key)
    exported.initialize_lapack()
    call = lambda: jax.jit(program.call).lower(*args)
stage()
lowered = call()
stage()
compiled = lowered.compile()
stage()
for _ in range(2):
    jax.block_until_ready(compiled(*args))
    stage()
temporaries = compiled.memory_analysis().temp_size_in_bytes / 2**20
print(json.dumps({"s": [b - a for a, b in zip(t, t[1:])], "mib": [m[0] for m in mib[1:]],
                  "peak_mib": mib[-1][1], "temporaries_mib": temporaries}))
"""
PROGRAM_STAGES = (
    "imports_s",
    "load_and_prepare_s",
    "trace_or_read_s",
    "lower_s",
    "compile_s",
    "first_run_s",
    "second_run_s",
)
PROGRAM_PATHS = ("jit", "exported")


def part_program(root: Path, repeats: int) -> dict:
    import json

    rows = []
    for set_name, a, b in PAIRS:
        src, tgt = (str(root / "bench" / set_name / f"{x}.off") for x in (a, b))
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, JFMAPS_CACHE_DIR=tmp)

            def probe(path):
                cmd = [sys.executable, "-c", PROGRAM_PROBE, src, tgt, path]
                r = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"the program probe failed:\n{r.stderr}")
                if path == "fill":
                    return None
                out = json.loads(r.stdout.strip().splitlines()[-1])
                mib = {f"{n[:-2]}_mib": v for n, v in zip(PROGRAM_STAGES, out["mib"], strict=True)}
                rest = {"peak_mib": out["peak_mib"], "temporaries_mib": out["temporaries_mib"]}
                return {**dict(zip(PROGRAM_STAGES, out["s"], strict=True)), **mib, **rest}

            probe("fill")  # fills the basis cache, the exported program and both compilation cache entries
            for path in PROGRAM_PATHS:
                probe(path)
            runs = {path: [] for path in PROGRAM_PATHS}
            for _ in range(repeats):  # alternating
                for path in PROGRAM_PATHS:
                    runs[path].append(probe(path))
        for path in PROGRAM_PATHS:
            med = {n: statistics.median(r[n] for r in runs[path]) for n in runs[path][0]}
            rows.append({"set": set_name, "pair": f"{a}-{b}", "path": path, **med})
            print(f"{set_name} {a}-{b} {path}: " + ", ".join(f"{n} {v:.2f}" for n, v in med.items()), flush=True)
    return {"repeats": repeats, "pairs": rows}


# argv: source, target, a JSON object of XLA compile options; one JSON line: the compile
# seconds, the median run seconds and a digest of the point map (no persistent cache).
COMPILE_PROBE = """
import hashlib, json, statistics, sys, time
import jax
import numpy as np
jax.config.update("jax_enable_x64", True)
from jfmaps import MatchConfig, load_mesh
from jfmaps.matching.config import DEFAULT_WEIGHTS
from jfmaps.matching.program import match_pair
from jfmaps.matching.shape import prepare_pair
from jfmaps.spectral.eigensolve import default_cache_dir
m1, m2 = load_mesh(sys.argv[1]), load_mesh(sys.argv[2])
s1, s2, cfg = prepare_pair(m1, m2, MatchConfig(), cache_dir=default_cache_dir() / "bases")
lowered = match_pair.trace(s1, s2, cfg, DEFAULT_WEIGHTS, None).lower()
t = time.perf_counter()
compiled = lowered.compile(compiler_options=json.loads(sys.argv[3]))
compile_s = time.perf_counter() - t
runs = []
for _ in range(3):
    t = time.perf_counter()
    out = jax.block_until_ready(compiled(s1, s2, DEFAULT_WEIGHTS, None))
    runs.append(time.perf_counter() - t)
digest = hashlib.sha256(np.asarray(out.p2p_21).tobytes()).hexdigest()
print(json.dumps({"compile_s": compile_s, "run_s": statistics.median(runs), "p2p": digest}))
"""
# XLA CPU options tried against the default (``{}``): the legacy LLVM emitters in place of
# the fusion emitters (openxla/xla#41173 names their compile cost), and a lower LLVM level
COMPILE_OPTIONS = ({}, {"xla_cpu_use_fusion_emitters": False}, {"xla_backend_optimization_level": 1})


def part_compile(root: Path, repeats: int) -> dict:
    import json

    set_name, a, b = PAIRS[1]
    src, tgt = (str(root / "bench" / set_name / f"{x}.off") for x in (a, b))
    runs: list[list[dict]] = [[] for _ in COMPILE_OPTIONS]
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, JFMAPS_CACHE_DIR=tmp)
        for i in range(repeats + 1):  # the first round fills the basis cache and is dropped
            for j, opts in enumerate(COMPILE_OPTIONS):
                cmd = [sys.executable, "-c", COMPILE_PROBE, src, tgt, json.dumps(opts)]
                r = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"the compile probe failed:\n{r.stderr}")
                if i:
                    runs[j].append(json.loads(r.stdout.strip().splitlines()[-1]))
    rows = []
    for opts, rs in zip(COMPILE_OPTIONS, runs, strict=True):
        row = {
            "options": opts,
            "compile_s": statistics.median(r["compile_s"] for r in rs),
            "run_s": statistics.median(r["run_s"] for r in rs),
            "same_map": all(r["p2p"] == runs[0][0]["p2p"] for r in rs),
        }
        rows.append(row)
        print(
            f"{opts}: compile {row['compile_s']:.2f} s, run {row['run_s']:.3f} s, same map {row['same_map']}",
            flush=True,
        )
    return {"repeats": repeats, "pair": f"{set_name}:{a}-{b}", "options": rows}


def part_memory(root: Path) -> dict:
    from _common import load_pair

    import jfmaps
    from jfmaps.matching.program import match_pair
    from jfmaps.matching.shape import prepare_pair

    set_name, a, b = PAIRS[0]
    pair = load_pair("bench", set_name, a, b, root)
    jfmaps.match(pair.mesh1, pair.mesh2)
    # XLA's own account of the default program's buffers (temporaries: one arena)
    s1, s2, cfg = prepare_pair(pair.mesh1, pair.mesh2, jfmaps.MatchConfig())
    analysis = match_pair.lower(s1, s2, cfg).compile().memory_analysis()
    program_mib = {
        "temporaries": analysis.temp_size_in_bytes / 2**20,
        "arguments": analysis.argument_size_in_bytes / 2**20,
        "outputs": analysis.output_size_in_bytes / 2**20,
    }
    groups: dict[str, int] = {}
    current = "anonymous"
    with open("/proc/self/smaps") as f:
        for line in f:
            head = line.split()
            if head and "-" in head[0] and len(head) >= 5 and ":" not in head[0]:
                path = head[5] if len(head) > 5 else ""
                current = (
                    "jaxlib (libjax_common.so)"
                    if "libjax_common" in path
                    else "heap"
                    if path == "[heap]"
                    else "anonymous"
                    if not path or path.startswith("[")
                    else "other libraries and files"
                )
            elif head and head[0] == "Rss:":
                groups[current] = groups.get(current, 0) + int(head[1])
    status = Path("/proc/self/status").read_text()
    hwm = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmHWM:"))
    mib = {k: v / 1024 for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}
    print(f"resident after the match: {mib}; peak {hwm / 1024:.0f} MiB; program {program_mib}", flush=True)
    return {"pair": f"{set_name}:{a}-{b}", "resident_mib": mib, "peak_mib": hwm / 1024, "program_mib": program_mib}


# `jfmaps match` as the console script runs it, with the exit as it is (``frozen``) or with
# the freeze at exit unregistered (``collected``; argv[1]); prints the times of the first
# mesh read and of console_main's return
EXIT_PROBE = """
import atexit, gc, sys, time
variant = sys.argv.pop(1)
import jfmaps.mesh.io as io
read, first = io.load_mesh, []
def load_mesh(*args, **kwargs):  # the first stage: the time of its first call
    first.append(time.time())
    return read(*args, **kwargs)
io.load_mesh = load_mesh
from jfmaps.cli.main import console_main
status = console_main(sys.argv[1:])
if variant == "collected":
    atexit.unregister(gc.freeze)
print("first", first[0])
print("returned", time.time())
sys.exit(status)
"""


def warm_alternating(root: Path, repeats: int, variants: tuple[str, ...], measure, keys: tuple[str, ...]) -> dict:
    """Per pair of `PAIRS`, in a cache folder filled by a first `jfmaps match SRC TGT --out
    m.txt --json`, ``measure(variant, args, env, folder)`` (a dict with ``keys``) of each
    variant, ``repeats`` rounds, the order alternating; medians per variant."""
    rows = []
    for set_name, a, b in PAIRS:
        src, tgt = (root / "bench" / set_name / f"{x}.off" for x in (a, b))
        runs: dict[str, list[dict]] = {v: [] for v in variants}
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, JFMAPS_CACHE_DIR=tmp + "/cache")
            args = ["match", str(src), str(tgt), "--out", "m.txt", "--json"]
            measured([sys.executable, "-m", "jfmaps.cli", *args], env, tmp)  # fills the caches
            for i in range(repeats):
                for variant in variants if i % 2 == 0 else variants[::-1]:
                    runs[variant].append(measure(variant, args, env, tmp))
        med = {v: {m: statistics.median(x[m] for x in rs) for m in keys} for v, rs in runs.items()}
        rows.append({"set": set_name, "pair": f"{a}-{b}", **med})
        print(f"{set_name} {a}-{b}: {med}", flush=True)
    return {"repeats": repeats, "pairs": rows}


def part_exit(root: Path, repeats: int) -> dict:
    import json
    import time

    def measure(variant, args, env, tmp):
        launched = time.time()
        r = measured([sys.executable, "-c", EXIT_PROBE, variant, *args], env, tmp)
        end = time.time()
        lines = r["stdout"].splitlines()
        at = {x.split()[0]: float(x.split()[1]) for x in lines if x.startswith(("first", "returned"))}
        report = json.loads(lines[0])
        return {
            **r,
            "first_stage_s": at["first"] - launched,
            "exit_s": end - at["returned"],
            "total_s": report["total_s"],
        }

    keys = ("wall_s", "cpu_s", "first_stage_s", "exit_s", "total_s")
    return warm_alternating(root, repeats, ("frozen", "collected"), measure, keys)


def part_prefetch(root: Path, repeats: int) -> dict:
    import json

    def measure(variant, args, env, tmp):
        hints = list(Path(tmp, "cache", "programs").glob("hint-*.txt"))
        before = [h.stat().st_mtime_ns for h in hints]
        if variant == "unhinted":
            for hint in hints:
                hint.unlink()
        r = measured([sys.executable, "-m", "jfmaps.cli", *args], env, tmp)
        if variant == "prefetched" and [h.stat().st_mtime_ns for h in hints] != before:
            raise SystemExit("the prefetched call rewrote its hint: it ran another program than hinted")
        report = json.loads(r["stdout"])
        return {**r, "basis_s": report["basis_s"], "match_s": report["match_s"]}

    return warm_alternating(
        root, repeats, ("prefetched", "unhinted"), measure, ("wall_s", "cpu_s", "basis_s", "match_s")
    )


DENSE_PAIR = ("faust_a", "tr_reg_086", "tr_reg_089")
STAGES_S = ("load_s", "basis_s", "match_s", "total_s")  # a call's own stage seconds (--json)


def part_dense(root: Path, repeats: int) -> dict:
    import hashlib
    import json
    import shutil
    import warnings

    from bench_scale import subdivided

    from jfmaps import Mesh, load_mesh, save_mesh

    set_name, a, b = DENSE_PAIR
    with tempfile.TemporaryDirectory() as tmp:
        paths, n = [], []
        for name in (a, b):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # (the shared meshes' known defects)
                mesh = load_mesh(root / "bench" / set_name / f"{name}.off")
            paths.append(Path(tmp) / f"{name}_l2.off")
            dense = Mesh(*subdivided(mesh, 2))
            save_mesh(dense, paths[-1])
            n.append(dense.n_vertices)
        env = dict(os.environ, JFMAPS_CACHE_DIR=tmp + "/cache")
        cmd = [sys.executable, "-m", "jfmaps.cli", "match", *map(str, paths), "--out", "m.txt", "--json"]

        def call() -> dict:
            r = measured(cmd, env, tmp)
            report = json.loads(r["stdout"])
            digest = hashlib.sha256(Path(tmp, "m.txt").read_bytes()).hexdigest()
            stages = {k: report[k] for k in STAGES_S}
            return {**{k: r[k] for k in ("wall_s", "cpu_s", "peak_mib")}, **stages, "map": digest}

        cold = call()
        warm = []
        for _ in range(repeats):
            shutil.rmtree(Path(tmp, "cache", "bases"))
            warm.append(call())
    keys = ("wall_s", "cpu_s", "peak_mib", *STAGES_S)
    med = {k: statistics.median(r[k] for r in warm) for k in keys}
    row = {
        "pair": f"{set_name}:{a}-{b} subdivided twice",
        "vertices": n,
        "cold": {k: cold[k] for k in keys},
        "warm": med,
        "warm_wall_runs": [r["wall_s"] for r in warm],
        "same_map": len({r["map"] for r in [cold, *warm]}) == 1,
    }
    print(f"dense {row['pair']} {n}: cold {cold['wall_s']:.1f} s, warm {med}, runs {row['warm_wall_runs']}", flush=True)
    return {"repeats": repeats, **row}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", default="whole,imports,memory")
    ap.add_argument("--repeats", type=int, default=5)
    add_json_flag(ap, "end_to_end")
    args = ap.parse_args()
    root = shared_root()
    parts = args.part.split(",")
    results = {}
    if "imports" in parts:
        results["imports"] = part_imports(args.repeats)
    if "whole" in parts:
        results["whole"] = part_whole(root, args.repeats)
    if "memory" in parts:
        results["memory"] = part_memory(root)
    # the parts written to files of their own: name -> (measure, units)
    own_files = {
        "program": (part_program, "seconds (wall), MiB (resident)"),
        "compile": (part_compile, "seconds (wall)"),
        "exit": (part_exit, "seconds (wall, CPU)"),
        "prefetch": (part_prefetch, "seconds (wall, CPU)"),
        "dense": (part_dense, "seconds (wall, CPU), MiB (peak)"),
    }
    for name, (part, units) in own_files.items():
        if name in parts:
            write_results(args.json.with_name(f"end_to_end_{name}.json"), units=units, **part(root, args.repeats))
    if results:
        write_results(args.json, units="seconds (wall, CPU), MiB (peak resident set)", **results)


if __name__ == "__main__":
    main()
