#!/usr/bin/python3
"""How far a COLMAP text scene's poses and its ground-truth depth agree, without any dense matcher.

For each view and its nearest neighbours in scene order (offsets --offsets), SIFT features are
matched (Lowe's ratio test), the matches that fit the scene's own relative pose (Sampson
distance < --max-sampson pixels) are triangulated with that pose, and each triangulated depth is
compared with the ground truth at the reference pixel (SCENE/depth/STEM.png, uint16 mm). The
printed table, by ground-truth depth range, is the best a depth method that trusts these poses
can do at those pixels: the median signed relative error (p - g) / g and the share within
--threshold metres. Also printed: how many pairs' matches disagree with the poses (median
Sampson distance above 2 px), a sign of pose error.

Needs Debian's python3-opencv (apt-get install python3-opencv).

    bench/triangulation_vs_ground_truth.py SCENE [--offsets 1,2] [--max-sampson 1] [--threshold 0.05]
"""

import argparse
import os
import sys

import numpy as np

try:
    import cv2
except ImportError:
    sys.exit('triangulation_vs_ground_truth: needs OpenCV for Python (apt-get install python3-opencv)')

EDGES = [0.5, 1, 1.5, 2, 3, 5, 10]


def read_colmap(scene):
    """(K, {name: (R, t)}) of a COLMAP text model with one PINHOLE camera; world-to-camera poses."""
    cams = [l.split() for l in open(os.path.join(scene, 'sparse', 'cameras.txt')) if l.strip() and l[0] != '#']
    if len(cams) != 1 or cams[0][1] != 'PINHOLE':
        sys.exit('%s: one PINHOLE camera expected' % scene)
    fx, fy, cx, cy = map(float, cams[0][4:8])
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    poses = {}
    lines = [l for l in open(os.path.join(scene, 'sparse', 'images.txt')) if not l.startswith('#')]
    for line in lines[0::2]:
        p = line.split()
        if len(p) < 10:
            continue
        qw, qx, qy, qz, tx, ty, tz = map(float, p[1:8])
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                      [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                      [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
        poses[p[9]] = (R, np.array([tx, ty, tz]))
    return K, poses


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scene')
    ap.add_argument('--offsets', default='1,2', help='neighbours at these distances in scene order, both sides')
    ap.add_argument('--max-sampson', type=float, default=1.0)
    ap.add_argument('--threshold', type=float, default=0.05)
    a = ap.parse_args()
    K, poses = read_colmap(a.scene)
    names = sorted(poses)
    K_inv = np.linalg.inv(K)
    sift = cv2.SIFT_create(4000)
    matcher = cv2.BFMatcher()
    features = {}
    for n in names:
        image = cv2.imread(os.path.join(a.scene, 'images', n), cv2.IMREAD_GRAYSCALE)
        if image is None:
            sys.exit('%s: cannot read' % os.path.join(a.scene, 'images', n))
        features[n] = sift.detectAndCompute(image, None)
    offsets = [int(o) for o in a.offsets.split(',')]
    rel_all, gt_all = [], []
    pairs = disagreeing = 0
    for i, ref in enumerate(names):
        gt_path = os.path.join(a.scene, 'depth', os.path.splitext(ref)[0] + '.png')
        gt = cv2.imread(gt_path, cv2.IMREAD_UNCHANGED)
        if gt is None:
            sys.exit('%s: cannot read' % gt_path)
        gt = gt.astype(np.float64) / 1000
        for j in [i + o for o in offsets] + [i - o for o in offsets]:
            if not 0 <= j < len(names):
                continue
            src = names[j]
            (k1, d1), (k2, d2) = features[ref], features[src]
            if d1 is None or d2 is None or len(d2) < 2:
                continue
            good = [m for m, n in matcher.knnMatch(d1, d2, k=2) if m.distance < 0.8 * n.distance]
            if len(good) < 8:
                continue
            p1 = np.float64([k1[g.queryIdx].pt for g in good])
            p2 = np.float64([k2[g.trainIdx].pt for g in good])
            R1, t1 = poses[ref]
            R2, t2 = poses[src]
            R = R2 @ R1.T
            t = t2 - R @ t1
            tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
            F = K_inv.T @ tx @ R @ K_inv
            x1 = np.hstack([p1, np.ones((len(p1), 1))])
            x2 = np.hstack([p2, np.ones((len(p2), 1))])
            Fx1, Ftx2 = x1 @ F.T, x2 @ F
            sampson = np.abs(np.sum(x2 * Fx1, 1)) / np.sqrt(Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2
                                                            + Ftx2[:, 1] ** 2)
            pairs += 1
            disagreeing += np.median(sampson) > 2
            fit = sampson < a.max_sampson
            if fit.sum() == 0:
                continue
            X = cv2.triangulatePoints(K @ np.hstack([np.eye(3), np.zeros((3, 1))]), K @ np.hstack([R, t[:, None]]),
                                      p1[fit].T, p2[fit].T)
            z = X[2] / X[3]
            u = np.clip(np.round(p1[fit, 0]).astype(int), 0, gt.shape[1] - 1)
            v = np.clip(np.round(p1[fit, 1]).astype(int), 0, gt.shape[0] - 1)
            g = gt[v, u]
            ok = (g >= EDGES[0]) & (g <= EDGES[-1]) & (z > 0)
            rel_all.append((z[ok] - g[ok]) / g[ok])
            gt_all.append(g[ok])
    rel, g = np.concatenate(rel_all), np.concatenate(gt_all)
    print('%s: %d views, %d pairs (offsets %s), %d with a median Sampson distance > 2 px under the scene\'s poses'
          % (a.scene, len(names), pairs, a.offsets, disagreeing))
    print('triangulated matches within %.1f px of the poses\' epipolar lines, against the ground truth:'
          % a.max_sampson)
    print('  depth m      points   within %2.0f cm   median (p - g) / g' % (a.threshold * 100))
    for lo, hi in zip(EDGES[:-1], EDGES[1:]):
        s = (g >= lo) & ((g < hi) | (hi == EDGES[-1]))
        if s.any():
            print('  %4.1f-%-4.1f %9d   %12.4f   %+18.4f' % (lo, hi, s.sum(), np.mean(np.abs(rel[s] * g[s]) < a.threshold),
                                                         np.median(rel[s])))
    print('  all        %9d   %12.4f   %+18.4f' % (len(g), np.mean(np.abs(rel * g) < a.threshold), np.median(rel)))


if __name__ == '__main__':
    main()
