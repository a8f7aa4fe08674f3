"""Minimal reproduction, for JAX's tracker, of a deserialized `jax.export` program crashing
the process on its first run on the CPU (jaxlib 0.9.2; reported as jax-ml/jax#29610 for
Cholesky and SVD).

    python bench/repro_export_lapack.py export       # writes eigh.jaxexport
    python bench/repro_export_lapack.py call         # new process, reads and runs it: segfault
    python bench/repro_export_lapack.py call --init  # lowers one small eigh first: runs

jaxlib's LAPACK kernels are initialised by the lowering rules of the linear-algebra
primitives (``jaxlib.lapack.prepare_lapack_call``); a process that only deserializes and
runs a program never lowers one, and the kernel's function pointer is still null. The same
holds for an executable loaded from JAX's persistent compilation cache after it. No jfmaps
code is involved; `jfmaps.matching.exported` lowers one small ``eigh`` before the first run.
"""

import argparse
import faulthandler

import jax
import jax.numpy as jnp
import numpy as np

PATH = "eigh.jaxexport"


def eigenvalues(a):
    return jnp.linalg.eigh(a).eigenvalues


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("step", choices=("export", "call"))
    p.add_argument("--init", action="store_true", help="lower one small eigh before the call")
    args = p.parse_args()
    faulthandler.enable()
    x = np.eye(3) + 0.1
    if args.step == "export":
        with open(PATH, "wb") as f:
            f.write(jax.export.export(jax.jit(eigenvalues))(x).serialize())
        print(f"wrote {PATH}")
        return
    if args.init:
        jax.jit(jnp.linalg.eigh).lower(np.eye(2))
    with open(PATH, "rb") as f:
        exported = jax.export.deserialize(bytearray(f.read()))
    print("eigenvalues", np.asarray(exported.call(x)))


if __name__ == "__main__":
    main()
