#!/usr/bin/env python3
"""How far a reconstruction's fused cloud reaches: its point count, the farthest point's
distance from the cloud's median, the 99th and 99.9th percentiles of that distance, how many
points lie beyond 1.5, 2 and 3 times the 99.9th, and the 1-99% extent per axis.

    PYTHONPATH=build/python /usr/bin/python3 bench/cloud_extent.py OUT

Far outliers show as a farthest distance many times the 99.9th percentile.
"""
import sys

import numpy as np
import vkdps


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    xyz = vkdps.read_reconstruction(sys.argv[1]).points()["xyz"].astype(np.float64)
    distance = np.linalg.norm(xyz - np.median(xyz, axis=0), axis=1)
    p99, p999 = np.percentile(distance, [99, 99.9])
    low, high = np.percentile(xyz, [1, 99], axis=0)
    beyond = [int((distance > f * p999).sum()) for f in (1.5, 2, 3)]
    print(f"{len(xyz)} points; farthest from the median {distance.max():.1f}; 99th percentile {p99:.1f}, "
          f"99.9th {p999:.1f}; beyond 1.5x / 2x / 3x the 99.9th: {beyond}; 1-99% extent {np.round(high - low, 1)}")


if __name__ == "__main__":
    main()
