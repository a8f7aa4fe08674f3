"""Where the device program's time goes, stage by stage, from XLA's own trace: the default
`match_pair` on a 5k pair (compiled, one warm-up run), its runs recorded by JAX's profiler
(`jax.profiler.trace`, a Perfetto trace), each executed XLA operation's self time (its
duration less that of the operations nested in it, a ``while`` loop's body for one)
attributed to the stage of `match_pair` that emitted it: `match_pair` runs each stage
under a named scope, ``stage:NAME`` (problem, fits, screening, repairs, choice,
finalists, finish, point_map), which the compiled module's text (`Compiled.as_text`)
carries in every instruction's ``op_name`` (a fusion or loop: in the instructions it
calls); the glue between the stages is "other". The operations of both CPU threads are
summed, so a stage's seconds are CPU seconds of XLA's work; beside them the wall time of
the traced call (under the profiler, which slows it). Median over the runs of each
stage's seconds.

    python bench/bench_stages.py [--runs 5] [--json bench/results/stages.json]
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import statistics
import tempfile
import time
from pathlib import Path

import jax
from _common import add_json_flag, load_pair, shared_root, write_results

from jfmaps import MatchConfig
from jfmaps.matching.config import DEFAULT_WEIGHTS
from jfmaps.matching.program import host_pair_is_far, match_pair
from jfmaps.matching.shape import pad_pair, prepare_pair

PAIR = ("faust_5k", "tr_reg_080", "tr_reg_085")


def op_stages(hlo: str) -> dict[str, str]:
    """{instruction name: stage} of a compiled module's text: the ``stage:NAME`` scope in
    an instruction's ``op_name`` (`match_pair` runs each stage under
    ``jax.named_scope("stage:NAME")``), "other" for a named one outside every stage; an
    instruction without metadata (a fusion, a wrapped reduction) takes the first scope
    found in the computation it calls, else in the computation it belongs to (a loop's
    body), else "other"."""
    scope = lambda line: m.group(1) if (m := re.search(r'op_name="[^"]*?stage:([^/"]+)', line)) else None  # noqa: E731
    own: dict[str, str] = {}
    unscoped: list[tuple[str, str, str | None]] = []  # (instruction, its computation, the computation it calls)
    first: dict[str, str] = {}  # computation -> the first stage named in it
    computation = ""
    for line in hlo.splitlines():
        head = re.match(r"^(?:ENTRY )?%(\S+) .*\{$", line)
        if head:
            computation = head.group(1)
            continue
        m = re.match(r"^\s+(?:ROOT )?%(\S+) = ", line)
        if not m:
            continue
        stage = scope(line)
        if stage:
            own[m.group(1)] = stage
            first.setdefault(computation, stage)
        elif "op_name=" in line:  # named, outside every stage (the glue between them)
            own[m.group(1)] = "other"
        else:
            called = re.search(r"calls=%([\w.\-]+)", line)
            unscoped.append((m.group(1), computation, called.group(1) if called else None))
    for name, within, called in unscoped:
        own[name] = first.get(called or "", first.get(within, "other"))
    return own


def _end(event: dict) -> float:
    return event["ts"] + event["dur"]


def _thread(event: dict) -> tuple:
    return event["pid"], event["tid"]


def self_times(events: list[dict], module: str) -> list[tuple[str, float]]:
    """(operation, self seconds) of the trace's operations of ``module``: each event's
    duration less that of the events nested in it on the same thread."""
    ops = sorted(
        (e for e in events if e.get("ph") == "X" and e.get("args", {}).get("hlo_module") == module),
        key=lambda e: (e["pid"], e["tid"], e["ts"], -e["dur"]),
    )
    out, stack = [], []  # stack: [event, child seconds] of the open events of one thread
    for e in ops + [None]:
        while stack and (e is None or _thread(e) != _thread(stack[-1][0]) or e["ts"] >= _end(stack[-1][0])):
            done, child = stack.pop()
            out.append((done["args"]["hlo_op"], (done["dur"] - child) / 1e6))
            if stack:
                stack[-1][1] += done["dur"]
        if e is not None:
            stack.append([e, 0.0])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5)
    add_json_flag(ap, "stages")
    args = ap.parse_args()
    set_name, a, b = PAIR
    pair = load_pair("bench", set_name, a, b, shared_root())
    s1, s2, cfg = prepare_pair(pair.mesh1, pair.mesh2, MatchConfig())
    s1, s2 = pad_pair(s1, s2)  # as jfmaps match runs it
    far = host_pair_is_far(s1.basis, s2.basis, cfg)
    compiled = match_pair.lower(s1, s2, cfg, DEFAULT_WEIGHTS, None, far).compile()
    stages = op_stages(compiled.as_text())
    run = lambda: jax.block_until_ready(compiled(s1, s2, DEFAULT_WEIGHTS, None))  # noqa: E731
    run()
    per_run, walls = [], []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            with jax.profiler.trace(tmp, create_perfetto_trace=True):
                t = time.perf_counter()
                run()
                walls.append(time.perf_counter() - t)
            trace = next(Path(tmp).rglob("perfetto_trace.json.gz"))
            events = json.load(gzip.open(trace))
            events = events["traceEvents"] if isinstance(events, dict) else events
        seconds: dict[str, float] = collections.defaultdict(float)
        for op, s in self_times(events, "jit_match_pair"):
            seconds[stages.get(op, "other")] += s
        per_run.append(seconds)
    names = sorted({n for r in per_run for n in r}, key=lambda n: -statistics.median(r.get(n, 0.0) for r in per_run))
    table = {n: statistics.median(r.get(n, 0.0) for r in per_run) for n in names}
    for n, s in table.items():
        print(f"{n}: {s:.3f} s", flush=True)
    print(f"wall (traced): {statistics.median(walls):.3f} s", flush=True)
    write_results(
        args.json,
        units="seconds (CPU seconds of XLA's operations, summed over threads; wall of the traced call)",
        pair=f"{set_name}:{a}-{b}",
        far=far,
        runs=args.runs,
        stages=table,
        wall_s=statistics.median(walls),
    )


if __name__ == "__main__":
    main()
