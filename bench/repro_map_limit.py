"""Minimal reproduction, for jaxlib's tracker, of XLA's CPU JIT dying at the kernel's limit of
memory mappings (found as a segfault of the whole test suite in one process).

    python bench/repro_map_limit.py            # keeps every program: segfault near the limit
    python bench/repro_map_limit.py --release  # drops JAX's caches at half of it: runs through

Each jitted function below is a new program; JAX's caches keep it, and on the CPU each live
program holds about nine memory mappings (jaxlib 0.9.2). At ``vm.max_map_count`` (65,530 by
default; as root, ``sysctl -w vm.max_map_count=20000`` gets there in a minute) XLA logs
"LLVM compilation error: Cannot allocate memory" and the process dies in a segmentation
fault inside ``backend_compile_and_load`` (libgcc's unwinder reads the unwind tables of JIT
code that was unmapped while still registered). No jfmaps code is involved.
"""

import argparse
import faulthandler

import jax
import jax.numpy as jnp


def mappings() -> tuple[int, int]:
    """(memory mappings of this process, vm.max_map_count)."""
    with open("/proc/self/maps", "rb") as maps:
        count = sum(1 for _ in maps)
    with open("/proc/sys/vm/max_map_count") as limit:
        return count, int(limit.read())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--release", action="store_true", help="jax.clear_caches() past half the limit")
    ap.add_argument("--programs", type=int, default=20_000, help="programs to compile")
    args = ap.parse_args()
    faulthandler.enable()
    keep = []
    for i in range(args.programs):
        f = jax.jit(lambda x, i=i: jnp.sin(x * i) @ x.T + i)
        f(jnp.ones((3, 3))).block_until_ready()
        keep.append(f)
        if i % 500 == 0:
            count, limit = mappings()
            print(f"{i} programs: {count} of {limit} mappings", flush=True)
            if args.release and count > limit // 2:
                jax.clear_caches()
    print("done")


if __name__ == "__main__":
    main()
