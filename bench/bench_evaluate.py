"""Whole-dataset evaluation: `jfmaps evaluate` against what a user would
otherwise script.

All bench pairs of faust_5k + tosca_5k (17) with the default recipe, three ways, each cold
(a fresh cache folder: no basis cache, no XLA compilation cache) and then warm (the same
folder again):

- ``evaluate``: one ``jfmaps evaluate MANIFEST --split bench --sets faust_5k,tosca_5k --out DIR``;
- ``cli``: 17 x (``jfmaps match A B --out map`` + ``jfmaps eval A B map --gt-src --gt-tgt --sym-src``);
- ``loop``: one Python process looping over ``jfmaps.match`` and ``jfmaps.geodesic_errors``
  (with the CLI's caches: bases in the cache folder, JAX's persistent compilation cache).

Every figure is recorded with the load average (``os.getloadavg``) at its start and end;
the machine is shared. The per-pair mean errors of the three must be equal (same maps).

    python bench/bench_evaluate.py                  # one round (upper bound on a busy machine)
    python bench/bench_evaluate.py --repeats 3      # medians of 3 rounds (quiet machine)
    python bench/bench_evaluate.py --pairs 3        # the first 3 pairs only (a quick check)
    python bench/bench_evaluate.py --repeats 3 --ways evaluate,cli --phases cold   # cold medians only
    python bench/bench_evaluate.py --strategies 4   # vmap vs lax.map vs loop on one bucket of 4 pairs

Writes to ``--json`` (default bench/results/evaluate.json; the other parts of that file
kept) part ``strategies`` (``--strategies``), ``cold`` (``--phases cold``: each round and the
median) or ``round`` (cold and warm medians), and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# the jfmaps command of this interpreter's environment (activated or not)
JFMAPS = str(Path(sys.executable).parent / "jfmaps") if (Path(sys.executable).parent / "jfmaps").exists() else "jfmaps"
SETS = ("faust_5k", "tosca_5k")
STRATEGIES = {"loop": "loop", "map": "map (`lax.map`)", "vmap": "vmap"}  # the table's names


def way_names(n_pairs: int) -> dict:
    return {
        "evaluate": "`jfmaps evaluate`",
        "loop": "Python loop over `jfmaps.match` + `geodesic_errors`",
        "cli": f"{n_pairs} x (`jfmaps match` + `jfmaps eval`)",
    }


def load() -> float:
    return os.getloadavg()[0]


def run(cmd: list[str], env: dict) -> str:
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-2000:]}")
    return res.stdout


def manifest_subset(root: Path, n_pairs: int | None, folder: Path) -> tuple[Path, list]:
    """The manifest to evaluate (the shared one, or a copy limited to the first pairs) and
    its pairs as `jfmaps.data.datasets.PairSpec` s."""
    from jfmaps.data.datasets import read_manifest

    manifest = root / "manifest.json"
    if n_pairs is not None:
        data = json.loads(manifest.read_text())
        bench, left = {}, n_pairs
        for s in SETS:
            entry = dict(data["bench"][s])
            entry["files"] = {k: str(root / v) for k, v in entry["files"].items()}
            entry["pairs"] = entry["pairs"][:left]
            left -= len(entry["pairs"])
            if entry["pairs"]:
                bench[s] = entry
        manifest = folder / "manifest.json"
        manifest.write_text(json.dumps({"bench": bench}))
    specs = read_manifest(manifest, "bench", [s for s in SETS if s in json.loads(manifest.read_text())["bench"]]).pairs
    return manifest, list(specs)


def way_evaluate(manifest: Path, sets: list[str], env: dict, out: Path) -> dict:
    t0 = time.perf_counter()
    rep = json.loads(
        run(
            [
                JFMAPS,
                "evaluate",
                str(manifest),
                "--split",
                "bench",
                "--sets",
                ",".join(sets),
                "--json",
                "--out",
                str(out),
            ],
            env,
        )
    )
    return {
        "s": time.perf_counter() - t0,
        "means": {r["pair"]: r["mean"] for r in rep["pairs"]},
        "maps": {r["pair"]: r["map"] for r in rep["pairs"]},
    }


def way_cli(specs, env: dict, out: Path) -> dict:
    t0 = time.perf_counter()
    means, maps = {}, {}
    for s in specs:
        m = out / s.set_name / f"{s.path1.stem}-{s.path2.stem}.txt"
        m.parent.mkdir(parents=True, exist_ok=True)
        run([JFMAPS, "match", str(s.path1), str(s.path2), "--out", str(m)], env)
        sym = ["--sym-src", str(s.sym1)] if s.sym1 is not None else []
        rep = json.loads(
            run(
                [
                    JFMAPS,
                    "eval",
                    str(s.path1),
                    str(s.path2),
                    str(m),
                    "--gt-src",
                    str(s.vts1),
                    "--gt-tgt",
                    str(s.vts2),
                    *sym,
                    "--json",
                ],
                env,
            )
        )
        means[s.name], maps[s.name] = rep["mean"], str(m)
    return {"s": time.perf_counter() - t0, "means": means, "maps": maps}


def way_loop(manifest: Path, sets: list[str], env: dict, out: Path) -> dict:
    t0 = time.perf_counter()
    rep = json.loads(
        run([sys.executable, str(Path(__file__)), "--loop-child", str(manifest), ",".join(sets), str(out)], env)
    )
    return {"s": time.perf_counter() - t0, **rep}


def loop_child(manifest: str, sets: str, out: str) -> None:
    """The ``loop`` way, in its own process: the CLI's caches, a loop over `jfmaps.match`."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jfmaps
    from jfmaps.data import load_pair, read_manifest

    cache = jfmaps.default_cache_dir()
    jax.config.update("jax_compilation_cache_dir", str(cache / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    means, maps = {}, {}
    for spec in read_manifest(manifest, "bench", sets.split(",")).pairs:
        pair = load_pair(spec)
        res = jfmaps.match(pair.mesh1, pair.mesh2, cache_dir=cache / "bases")
        m = Path(out) / spec.set_name / f"{spec.path1.stem}-{spec.path2.stem}.txt"
        jfmaps.write_p2p(m, res.p2p_21)
        means[spec.name] = jfmaps.geodesic_errors(pair.mesh1, res.p2p_21, pair.gt).mean
        maps[spec.name] = str(m)
    print(json.dumps({"means": means, "maps": maps}))


def strategies(n_pairs: int, repeats: int, order: str = "loop,map,vmap") -> dict:
    """The device part of one bucket (the first ``n_pairs`` tosca_5k pairs, default recipe)
    with each strategy of `jfmaps.matching.batch`: first call (compilation included) and the median
    of ``repeats`` further calls; the maps compared with the first strategy's. The
    ``strategies`` part."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jfmaps
    from jfmaps.data import load_pair, read_manifest
    from jfmaps.matching.batch import match_pairs

    sys.path.insert(0, str(HERE))
    from _common import machine, print_part, shared_root

    config = jfmaps.MatchConfig()
    cache = Path(tempfile.mkdtemp(prefix="jfmaps-bench15-bases-"))
    specs = read_manifest(shared_root(), "bench", ["tosca_5k"]).pairs[:n_pairs]
    shapes = {}
    pairs = []
    for spec in specs:
        pair = load_pair(spec)
        for p, m in ((spec.path1, pair.mesh1), (spec.path2, pair.mesh2)):
            if p not in shapes:
                shapes[p] = jfmaps.prepare_shape(m, config, cache_dir=cache)
        pairs.append((shapes[spec.path1], shapes[spec.path2]))
    print(machine())
    print(f"{len(pairs)} tosca_5k pairs, one bucket, default recipe\n")
    ref, rows = None, []
    for strategy in order.split(","):
        l0 = load()
        t0 = time.perf_counter()
        res = match_pairs(pairs, config, strategy=strategy, max_waste=1.0)
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = match_pairs(pairs, config, strategy=strategy, max_waste=1.0)
            times.append(time.perf_counter() - t0)
        ref = ref or [r.p2p_21 for r in res]
        same = sum(np.array_equal(r.p2p_21, q) for r, q in zip(res, ref))  # vs the first strategy run
        med = statistics.median(times)
        rows.append(
            {
                "strategy": STRATEGIES.get(strategy, strategy),
                "first_s": first,
                "second_s": med,
                "per_pair_s": med / len(pairs),
                "same_maps": int(same),
                "pairs": len(pairs),
                "load": [l0, load()],
                "iterations": [r.iterations for r in res],
            }
        )
        print(f"  {strategy} done", flush=True)
    shutil.rmtree(cache, ignore_errors=True)
    print_part("evaluate", "strategies", rows)
    return {"strategies": {"rows": rows, "repeats": repeats}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--pairs", type=int, default=None, help="only the first N pairs")
    ap.add_argument("--ways", default="evaluate,loop,cli")
    ap.add_argument("--phases", default="cold,warm", help="cold, warm or both (cold: a fresh cache folder)")
    # (not _common.add_json_flag: _common loads jax, imported here only where needed)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "evaluate.json")
    ap.add_argument(
        "--strategies",
        type=int,
        default=None,
        metavar="N",
        help="instead: the strategies of jfmaps.matching.batch on one bucket of N pairs",
    )
    ap.add_argument("--order", default="loop,map,vmap", help="with --strategies: the order of the runs")
    ap.add_argument("--loop-child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.loop_child:
        return loop_child(*args.loop_child)
    sys.path.insert(0, str(HERE))
    from _common import write_parts

    if args.strategies:
        write_parts(args.json, strategies(args.strategies, max(args.repeats, 1), args.order), units="seconds")
        return
    import numpy as np
    from _common import machine, print_part, shared_root

    work = Path(tempfile.mkdtemp(prefix="jfmaps-bench15-"))
    manifest, specs = manifest_subset(shared_root(), args.pairs, work)
    sets = list(dict.fromkeys(s.set_name for s in specs))
    ways = args.ways.split(",")
    phases = args.phases.split(",")
    if phases not in (["cold"], ["warm"], ["cold", "warm"]):
        raise SystemExit("--phases: cold, warm or cold,warm")
    rows = {w: {ph: [] for ph in phases} for w in ways}
    means, maps = {}, {}
    try:
        for r in range(args.repeats):
            for w in ways:
                cache = work / f"cache-{w}-{r}"
                env = dict(os.environ, JFMAPS_CACHE_DIR=str(cache))
                for phase in phases:
                    out = work / f"out-{w}-{r}-{phase}"
                    l0 = load()
                    if w == "evaluate":
                        res = way_evaluate(manifest, sets, env, out)
                    elif w == "cli":
                        res = way_cli(specs, env, out)
                    else:
                        res = way_loop(manifest, sets, env, out)
                    rows[w][phase].append({"s": res["s"], "load": [l0, load()]})
                    means[(w, phase, r)], maps[(w, phase, r)] = res["means"], res["maps"]
                    print(
                        f"{w:8s} {phase} round {r}: {res['s']:7.1f} s (load {l0:.1f} -> {load():.1f})",
                        file=sys.stderr,
                        flush=True,
                    )
                shutil.rmtree(cache, ignore_errors=True)
        # same maps, same errors
        ref = next(iter(means))
        names = list(means[ref])
        same_maps = {
            k: sum(np.array_equal(np.loadtxt(maps[k][n]), np.loadtxt(maps[ref][n])) for n in names) for k in maps
        }
        diff = {k: max(abs(means[k][n] - means[ref][n]) for n in names) for k in means}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    summary = {
        "pairs": len(specs),
        "repeats": args.repeats,
        "times": rows,
        "median_s": {w: {ph: statistics.median(x["s"] for x in rows[w][ph]) for ph in rows[w]} for w in ways},
        "mean_error": {w: float(np.mean(list(means[(w, phases[0], 0)].values()))) for w in ways},
        "max_mean_diff_vs_first": {f"{k[0]}/{k[1]}/{k[2]}": v for k, v in diff.items()},
        "identical_maps_vs_first": {f"{k[0]}/{k[1]}/{k[2]}": f"{v}/{len(names)}" for k, v in same_maps.items()},
    }
    med = summary["median_s"]
    print(f"{machine()}\n{len(specs)} pairs, {args.repeats} round(s)\n")
    table = []
    for w in ways:
        row = {"way": way_names(len(specs))[w]}
        row["load"] = "; ".join(f"{x['load'][0]:.1f}-{x['load'][1]:.1f}" for ph in phases for x in rows[w][ph])
        for ph in phases:
            row[f"{ph}_s"] = med[w][ph]
            if "evaluate" in med:
                row[f"{ph}_ratio"] = med[w][ph] / med["evaluate"][ph]
        if phases == ["cold"]:  # each round too
            row |= {f"round{r}_s": x["s"] for r, x in enumerate(rows[w]["cold"])}
            row["median_s"] = row.pop("cold_s")
            if "cold_ratio" in row:
                row["ratio"] = row.pop("cold_ratio")
        table.append(row)
    part = "cold" if phases == ["cold"] else "round"
    print_part("evaluate", part, table)
    print(f"\nmean error per way: {summary['mean_error']}")
    print(f"identical maps vs {ref}: {summary['identical_maps_vs_first']}")
    print(f"largest per-pair mean difference: {max(diff.values()):.2e}")
    write_parts(args.json, {part: {"rows": table, **summary}}, units="seconds")


if __name__ == "__main__":
    main()
