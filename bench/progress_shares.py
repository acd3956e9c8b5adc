#!/usr/bin/env python3
"""The classic method's progress against its clock: for each stage run() reports, the
fraction it reports and the fraction of the forward's wall time elapsed by then.

    PYTHONPATH=build/python LP_NUM_THREADS=2 /usr/bin/python3 bench/progress_shares.py [--sources N] [--size WxH]

The stage weights in src/net/classic_stereo.cpp (record_stages) are right where the two columns agree.
"""
import argparse
import os
import time

import vkdps

SAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "samples", "mvs_test_00000")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sources", type=int, default=1, help="source views (the sample's second image, repeated)")
    parser.add_argument("--size", default=None, help="WIDTHxHEIGHT (default: the sample's 640x480)")
    parser.add_argument("--runs", type=int, default=2)
    args = parser.parse_args()
    scene = vkdps.load_scene(SAMPLE)
    images = [vkdps.read_image(v.image_path) for v in scene.views]
    views = [images[0]] + [images[1]] * args.sources
    poses = [scene.views[0].pose] + [scene.views[1].pose] * args.sources
    estimator = vkdps.DepthEstimator(vkdps.Context(), method="classic")
    estimator.run(views, scene.views[0].K, poses, size=args.size)  # pipelines compiled, buffers made
    for run in range(args.runs):
        calls = []
        start = time.perf_counter()
        estimator.run(views, scene.views[0].K, poses, size=args.size,
                      progress=lambda stage, fraction: calls.append((stage, fraction, time.perf_counter() - start)))
        total = calls[-1][2]
        print(f"run {run + 1}: {total:.3f} s")
        for stage, fraction, elapsed in calls:
            print(f"  {stage:12s} reported {fraction:.3f}  elapsed {elapsed / total:.3f}")


if __name__ == "__main__":
    main()
