#!/usr/bin/python3
"""The first forward of a process against its steady ones, with and without warm_up().

    PYTHONPATH=build/python bench/first_forward.py WEIGHTS [--size 320x240] [--labels 64]
                                                   [--sources 1] [--rounds 3]

WEIGHTS: a vkdps weights file (`vkdps make-weights` or `vkdps convert`). Each round
starts two processes in turn on the same synthetic textured views: one runs a fresh
DPSNet estimator's first three forwards, the other calls warm_up() of their size
first. Each line gives the estimator's construction (which creates DPSNet's
pipelines: the weights are loaded before), warm_up()'s seconds, the three forwards'
seconds, the first forward's pipeline_seconds, the first over the median of the
other two, and construction plus first forward over that median. The last line is
the whole result as JSON.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np


def child(args):
    import vkdps

    w, h = map(int, args.size.split('x'))
    rng = np.random.default_rng(7)
    texture = rng.uniform(0, 255, size=(h, w + 8 * args.sources, 3)).astype(np.uint8)
    images = [np.ascontiguousarray(texture[:, 8 * i:8 * i + w]) for i in range(args.sources + 1)]
    K = np.array([[0.9 * w, 0, w / 2], [0, 0.9 * w, h / 2], [0, 0, 1]])
    poses = []
    for i in range(args.sources + 1):
        pose = np.eye(4)[:3]
        pose[0, 3] = -0.05 * i
        poses.append(pose)
    context = vkdps.Context()
    weights = vkdps.Weights.load(args.weights)
    start = time.perf_counter()
    estimator = vkdps.DepthEstimator(context, weights)
    out = {'warm_up': args.child == 'warm', 'device': context.device.name,
           'construct_s': time.perf_counter() - start}
    if args.child == 'warm':
        start = time.perf_counter()
        estimator.warm_up(w, h, args.labels, args.sources)
        out['warm_up_s'] = time.perf_counter() - start
    out['forwards_s'], out['pipeline_s'] = [], []
    for _ in range(3):
        start = time.perf_counter()
        result = estimator.run(images, K, poses, labels=args.labels)
        out['forwards_s'].append(time.perf_counter() - start)
        out['pipeline_s'].append(result.pipeline_seconds)
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('weights')
    ap.add_argument('--size', default='320x240', help='WIDTHxHEIGHT')
    ap.add_argument('--labels', type=int, default=64)
    ap.add_argument('--sources', type=int, default=1)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--child', choices=['cold', 'warm'], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    rows = []
    print('%-8s %11s %10s %9s %9s %9s %12s %13s %17s' %
          ('process', 'construct s', 'warm_up s', 'first s', 'second s', 'third s', 'pipelines s', 'first/steady',
           '(construct+first)/steady'))
    for _ in range(args.rounds):
        for mode in ('cold', 'warm'):
            command = [sys.executable, __file__, args.weights, '--size', args.size, '--labels', str(args.labels),
                       '--sources', str(args.sources), '--child', mode]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f'failed ({done.returncode}): {" ".join(command)}\n{done.stderr[-3000:]}')
            row = json.loads(done.stdout.strip().splitlines()[-1])
            first, rest = row['forwards_s'][0], row['forwards_s'][1:]
            row['first_over_steady'] = first / statistics.median(rest)
            row['construct_and_first_over_steady'] = (row['construct_s'] + first) / statistics.median(rest)
            rows.append(row)
            warm_up = '%.2f' % row['warm_up_s'] if 'warm_up_s' in row else '-'
            print('%-8s %11.2f %10s %9.2f %9.2f %9.2f %12.2f %12.2fx %16.2fx' %
                  (mode, row['construct_s'], warm_up, first, rest[0], rest[1], row['pipeline_s'][0],
                   row['first_over_steady'], row['construct_and_first_over_steady']))
    print(json.dumps({'size': args.size, 'labels': args.labels, 'sources': args.sources, 'runs': rows}))


if __name__ == '__main__':
    main()
