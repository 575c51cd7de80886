"""Regenerate the Mitsuba references of the radiance tests.

    .venv/bin/python tests/references/make_references.py [--spp 2048] [--batches 32]

For each scene in tests/references/scenes/, renders Mitsuba 3's `path`
integrator (independent sampler, box filter, no Russian roulette,
max_depth = nbounces + 2) in --batches independent batches and stores the
per-pixel mean and standard error of the mean in <name>.npz (float32, small).
"""
import argparse
import glob
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--batches", type=int, default=32)
    args = ap.parse_args()
    import tracer
    from tracer import reference
    for path in sorted(glob.glob(os.path.join(HERE, "scenes", "*.json"))):
        name = os.path.splitext(os.path.basename(path))[0]
        scene = tracer.load_scene(path)
        mean, se = reference.render_mitsuba(scene, spp=args.spp, batches=args.batches, seed=7)
        np.savez_compressed(os.path.join(HERE, name + ".npz"), mean=mean.astype(np.float32),
                            se=se.astype(np.float32), spp=args.spp, batches=args.batches)
        print(f"{name}: {mean.shape[1]}x{mean.shape[0]}, {args.spp} spp in {args.batches} batches, "
              f"peak {mean.max():.4f}")


if __name__ == "__main__":
    main()
