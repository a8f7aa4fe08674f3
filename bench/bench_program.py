"""A change must keep `jfmaps match`'s speed and maps: two checkouts side by side.

`jfmaps match` (CLI, fresh processes) of the code before the redesign (a checkout given
by ``--before``, imported through PYTHONPATH) and of this checkout, alternating, cold
(empty basis and compilation caches) then warm (the same call again); medians.

    git worktree add /tmp/jfmaps_before c5f5472   # the last commit before the redesign
    python bench/bench_program.py --before /tmp/jfmaps_before [--repeats 3]

The maps of every bench pair before and after are compared by `--part maps`: point maps
of the default recipe dumped by each checkout (`--dump FILE`, run once per checkout).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
from _common import cli_match_times, shared_root

SETS = ("faust_5k", "tosca_5k", "faust_a", "scape_a", "smal_r")
TIME_PAIRS = (("faust_5k", "tr_reg_080", "tr_reg_085"), ("scape_a", "mesh055", "mesh056"))


def part_time(root: Path, before: Path, repeats: int) -> None:
    pairs = [tuple(root / "bench" / s / f"{x}.off" for x in (a, b)) for s, a, b in TIME_PAIRS]
    here = Path(__file__).resolve().parents[1]
    med = cli_match_times(
        pairs, {"before": ([], {"PYTHONPATH": str(before)}), "after": ([], {"PYTHONPATH": str(here)})}, repeats
    )
    print(
        f"\n| pair | before cold s | after cold s | after / before | before warm s | after warm s | "
        f"after / before | (medians of {repeats}, alternating; load {os.getloadavg()[0]:.1f}) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for p, (s, a, b) in enumerate(TIME_PAIRS):
        bc, ac, bw, aw = (med[p, v, c] for c in ("cold", "warm") for v in ("before", "after"))
        print(f"| {s} {a}-{b} | {bc:.2f} | {ac:.2f} | {ac / bc:.2f} | {bw:.2f} | {aw:.2f} | {aw / bw:.2f} | |")


def dump(path: Path, root: Path) -> None:
    """The default recipe's point map and functional map of every bench pair (keys
    ``SET/A/B/p2p_21`` and ``SET/A/B/C_12``), with the checkout on sys.path."""
    code = f"""
import sys, warnings, numpy as np, jax
jax.config.update('jax_enable_x64', True)
warnings.simplefilter('ignore')
from jfmaps import match, load_shared_pair, shared_pairs
out = {{}}
for s in {SETS!r}:
    for a, b in shared_pairs('bench', s):
        pair = load_shared_pair('bench', s, a, b)
        r = match(pair.mesh1, pair.mesh2, cache_dir={str(path.parent / "cache")!r})
        out[f'{{s}}/{{a}}/{{b}}/p2p_21'] = r.p2p_21
        out[f'{{s}}/{{a}}/{{b}}/C_12'] = r.C_12
np.savez({str(path)!r}, **out)
"""
    subprocess.run([sys.executable, "-c", code], check=True)


def part_maps(before: Path, after: Path) -> None:
    a, b = np.load(before), np.load(after)
    for kind, what in (("p2p_21", "point maps"), ("C_12", "functional maps (bit for bit)")):
        keys = sorted(k for k in a.files if k.endswith("/" + kind))
        same = [k for k in keys if k in b.files and np.array_equal(a[k], b[k])]
        print(f"\n{len(same)} of {len(keys)} bench pairs give identical {what}")
        for k in keys:
            if k not in same:
                diff = np.mean(a[k] != b[k]) if k in b.files else 1.0
                print(f"  {k}: {diff:.4%} of entries differ")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("time", "maps"), default="time")
    ap.add_argument("--before", type=Path, help="time: checkout before the redesign; maps: its dump (.npz)")
    ap.add_argument("--after", type=Path, help="maps: this checkout's dump (.npz)")
    ap.add_argument("--dump", type=Path, help="write this checkout's bench maps to FILE.npz and stop")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    if args.dump:
        dump(args.dump, shared_root())
    elif args.part == "time":
        part_time(shared_root(), args.before, args.repeats)
    else:
        part_maps(args.before, args.after)


if __name__ == "__main__":
    main()
