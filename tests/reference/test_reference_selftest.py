#!/usr/bin/python3
"""Self-test of the PyTorch DPSNet reference (tests/reference/dpsnet_torch.py).

    /usr/bin/python3 tests/reference/test_reference_selftest.py

Uses 2 torch threads (VKDPS_TORCH_THREADS overrides; on a machine whose cores
are busy with other work, 1 thread is much faster because OpenMP barriers stall).

Plain script: prints one line per check and `selftest: P passed, F failed`;
exit code 0 when everything passed, 1 otherwise.
"""

import json
import os
import sys
import tempfile
import time
import traceback
import zipfile

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import dpsnet_torch as D  # noqa: E402
import make_case  # noqa: E402

torch.set_num_threads(int(os.environ.get('VKDPS_TORCH_THREADS', '2')))
CHECKS = []


def check(fn):
    CHECKS.append(fn)
    return fn


def _small_inputs(H=128, W=128, N=1, seed=3):
    g = torch.Generator().manual_seed(seed)
    ref = torch.rand(3, H, W, generator=g, dtype=torch.float64) * 2 - 1
    src = torch.rand(N, 3, H, W, generator=g, dtype=torch.float64) * 2 - 1
    K = torch.tensor([[0.8 * W, 0, W / 2], [0, 0.8 * W, H / 2], [0, 0, 1]], dtype=torch.float64)
    poses = torch.zeros(N + 1, 3, 4, dtype=torch.float64)
    poses[:, :, :3] = torch.eye(3, dtype=torch.float64)
    for j in range(N):
        poses[j + 1, 0, 3] = 0.2 * (j + 1)
        poses[j + 1, 1, 3] = -0.05
    return ref, src, K, poses


@check
def parameter_count_and_names():
    m = D.DPSNet(64, 0.5)
    n = D.count_parameters(m)
    assert n == 4190432, 'parameter count %d != 4190432' % n
    sd = m.state_dict()
    assert len(sd) == D.STATE_ENTRIES, len(sd)
    no_nbt = [k for k in sd if not k.endswith('num_batches_tracked')]
    assert len(no_nbt) == D.STATE_ENTRIES_NO_NBT, len(no_nbt)
    expect = {
        'feature_extraction.firstconv.0.0.weight': (32, 3, 3, 3),
        'feature_extraction.firstconv.4.1.running_var': (32,),
        'feature_extraction.layer1.2.conv1.0.0.weight': (32, 32, 3, 3),
        'feature_extraction.layer2.0.conv1.0.0.weight': (64, 32, 3, 3),
        'feature_extraction.layer2.0.conv1.0.1.running_mean': (64,),
        'feature_extraction.layer2.0.conv2.0.weight': (64, 64, 3, 3),
        'feature_extraction.layer2.15.conv2.1.weight': (64,),
        'feature_extraction.layer2.0.downsample.0.weight': (64, 32, 1, 1),
        'feature_extraction.layer2.0.downsample.1.bias': (64,),
        'feature_extraction.layer3.0.downsample.0.weight': (128, 64, 1, 1),
        'feature_extraction.layer4.2.conv2.0.weight': (128, 128, 3, 3),
        'feature_extraction.branch1.1.0.weight': (32, 128, 1, 1),
        'feature_extraction.branch4.1.1.running_var': (32,),
        'feature_extraction.lastconv.0.0.weight': (128, 320, 3, 3),
        'feature_extraction.lastconv.2.weight': (32, 128, 1, 1),
        'convs.0.0.weight': (128, 33, 3, 3),
        'convs.4.0.weight': (64, 96, 3, 3),
        'convs.6.0.weight': (1, 32, 3, 3),
        'dres0.0.0.weight': (32, 64, 3, 3, 3),
        'dres0.2.1.running_mean': (32,),
        'dres4.2.0.weight': (32, 32, 3, 3, 3),
        'classify.0.0.weight': (32, 32, 3, 3, 3),
        'classify.0.1.weight': (32,),
        'classify.2.weight': (1, 32, 3, 3, 3),
    }
    for k, shp in expect.items():
        assert k in sd, 'missing key ' + k
        assert tuple(sd[k].shape) == shp, '%s shape %s != %s' % (k, tuple(sd[k].shape), shp)
    for k in sd:
        assert not k.startswith('feature_extraction.layer3.1.downsample'), k
        assert 'layer1.0.downsample' not in k and 'layer4.0.downsample' not in k, k
    # dilation / padding of layer4 and the context network
    c = m.feature_extraction.layer4[0].conv1[0][0]
    assert c.dilation == (2, 2) and c.padding == (2, 2)
    for i, dil in enumerate((1, 2, 4, 8, 16, 1, 1)):
        cv = m.convs[i][0]
        assert cv.dilation == (dil, dil) and cv.padding == (dil, dil) and cv.bias is None
    return '%d parameters, %d state entries (%d without num_batches_tracked)' % (
        n, len(sd), len(no_nbt))


@check
def checkpoints_roundtrip():
    L = 3
    m = D.randomize_weights(D.DPSNet(L, 0.5), seed=11)
    bn = m.feature_extraction.layer2[5].conv1[0][1]
    assert bn.running_var.min() >= 0.5 and bn.running_var.max() <= 1.5
    assert bn.running_mean.abs().max() > 0 and (bn.weight - 1).abs().max() > 0.05
    ref, src, K, poses = _small_inputs(128, 128, 1)
    m32 = m.float()
    with torch.no_grad():
        base = m32(ref, src, K, poses)
    outs = {}
    with tempfile.TemporaryDirectory() as td:
        variants = [('legacy', False, False, False), ('zip', True, False, False),
                    ('legacy_module_nonbt', False, True, True), ('zip_module', True, True, False)]
        for name, z, pre, drop in variants:
            p = os.path.join(td, name + '.pth.tar')
            D.save_checkpoint(m32, p, zip_format=z, module_prefix=pre,
                              drop_num_batches_tracked=drop)
            assert zipfile.is_zipfile(p) == z, '%s: zip format flag wrong' % name
            raw = torch.load(p, map_location='cpu')
            assert set(raw) == {'state_dict', 'epoch'} and raw['epoch'] == 0
            keys = list(raw['state_dict'])
            assert all(k.startswith('module.') for k in keys) == pre, name
            assert any(k.endswith('num_batches_tracked') for k in keys) == (not drop), name
            assert len(keys) == (D.STATE_ENTRIES_NO_NBT if drop else D.STATE_ENTRIES), name
            assert all(v.dtype == torch.float32 for k, v in raw['state_dict'].items()
                       if not k.endswith('num_batches_tracked'))
            m2 = D.load_checkpoint(p, L, 0.5)
            sd2 = m2.state_dict()
            for k, v in m32.state_dict().items():
                if not k.endswith('num_batches_tracked'):
                    assert torch.equal(v, sd2[k]), '%s: %s differs' % (name, k)
            if name in ('legacy', 'zip'):
                with torch.no_grad():
                    outs[name] = m2(ref, src, K, poses)
    for name, o in outs.items():
        for a, b in zip(base, o):
            assert torch.equal(a, b), '%s: outputs differ (max %g)' % (name, (a - b).abs().max())
    return ('legacy and zip load back with identical outputs; module. prefix and dropped '
            'num_batches_tracked load back with identical tensors')


@check
def warp_identity_pose():
    g = torch.Generator().manual_seed(5)
    C, H4, W4 = 7, 21, 26
    feat = torch.randn(C, H4, W4, generator=g, dtype=torch.float64)
    K4 = torch.tensor([[23.7, 0, 12.9], [0, 24.1, 10.2], [0, 0, 1]], dtype=torch.float64)
    depths = D.plane_depths(16, 0.5) + [0.37, 2.9, 1e3]
    R, t = D.relative_pose(torch.eye(3, 4, dtype=torch.float64) + 0,
                           torch.eye(3, 4, dtype=torch.float64))
    w, mask, uv = D.plane_sweep_warp(feat, depths, K4, R, t)
    assert w.shape == (C, len(depths), H4, W4)
    # every interior pixel must be in range (boundary pixels may round out by 1 ulp)
    assert bool(mask[:, 1:-1, 1:-1].all()), 'interior pixel masked under identity pose'
    ref = feat.unsqueeze(1).expand_as(w)
    m = mask.unsqueeze(0).expand_as(w)
    err = (w - ref)[m].abs().max().item()
    assert err < 1e-12, 'identity warp error %g' % err
    assert bool((w[~m] == 0).all())
    # and with a generic (non-identity) world pose shared by both cameras
    P = torch.zeros(3, 4, dtype=torch.float64)
    P[:, :3] = torch.from_numpy(make_case.rotation([0.3, -1, 0.2], 0.4))
    P[:, 3] = torch.tensor([0.3, -0.2, 1.1])
    R, t = D.relative_pose(P, P)
    w2, mask2, _ = D.plane_sweep_warp(feat, depths, K4, R, t)
    assert bool(mask2[:, 1:-1, 1:-1].all())
    m2 = mask2.unsqueeze(0).expand_as(w2)
    err2 = (w2 - ref)[m2].abs().max().item()
    assert err2 < 1e-9, 'identity (P_ref == P_src) warp error %g' % err2
    return 'max error %.1e (identity R,t), %.1e (P_src == P_ref); %d/%d samples in range' % (
        err, err2, int(mask.sum()), mask.numel())


@check
def warp_translation_and_out_of_range_zero():
    # pure x translation: u' = x + fx4 * tx / d; pick d for a shift of exactly 2.5 px
    g = torch.Generator().manual_seed(6)
    C, H4, W4 = 3, 9, 17
    feat = torch.randn(C, H4, W4, generator=g, dtype=torch.float64)
    fx = 10.0
    K4 = torch.tensor([[fx, 0, 8.0], [0, fx, 4.0], [0, 0, 1]], dtype=torch.float64)
    tx, shift = 0.5, 2.5
    d = fx * tx / shift
    R = torch.eye(3, dtype=torch.float64)
    t = torch.tensor([tx, 0.0, 0.0], dtype=torch.float64)
    w, mask, uv = D.plane_sweep_warp(feat, [d], K4, R, t)
    w = w[:, 0]
    assert torch.allclose(uv[0, ..., 0] - torch.arange(W4, dtype=torch.float64), torch.full((H4, W4), shift, dtype=torch.float64))
    n_in = int(W4 - 1 - shift) + 1        # x with x + 2.5 <= W4-1
    exp = 0.5 * (feat[:, :, 2:2 + n_in] + feat[:, :, 3:3 + n_in])
    assert torch.allclose(w[:, :, :n_in], exp, atol=1e-12), 'half-pixel shift mismatch'
    # x = W4-3 samples at W4-0.5: grid_sample would blend with zero padding; must be zero
    assert bool((w[:, :, n_in:] == 0).all()), 'out-of-range sample not zero'
    assert not bool(mask[:, n_in:].any())
    # the plane at infinity under pure translation is the identity
    w0, m0, _ = D.plane_sweep_warp(feat, D.plane_depths(8, 0.5)[:1], K4, R, t)
    assert torch.allclose(w0[:, 0][:, m0[0]], feat[:, m0[0]], atol=1e-12)
    return 'shift 2.5 px reproduced; samples beyond W4-1 are zero'


@check
def conv3d_matches_native():
    g = torch.Generator().manual_seed(8)
    worst = {}
    for dt in (torch.float64, torch.float32):
        conv = D.Conv3d(5, 4, kernel_size=3, padding=1, stride=1, bias=False).to(dt)
        with torch.no_grad():
            conv.weight.copy_(torch.randn(conv.weight.shape, generator=g))
            x = torch.randn(2, 5, 6, 7, 9, generator=g).to(dt)
            a = conv._forward(x, True)
            b = torch.nn.functional.conv3d(x, conv.weight, None, 1, 1)
        err = ((a - b).abs().max() / b.abs().max()).item()
        worst[str(dt)] = err
        assert a.shape == b.shape and err < (1e-13 if dt == torch.float64 else 1e-5), (dt, err)
    return 'relative error float64 %.1e, float32 %.1e' % (worst['torch.float64'], worst['torch.float32'])


@check
def feature_size_rule_and_min_size():
    m = D.DPSNet(4, 0.5)
    for (H, W) in ((129, 131), (130, 170), (143, 128)):
        H4, W4 = D.feature_size(H), D.feature_size(W)
        assert H4 == ((H - 1) // 2) // 2 + 1 and W4 == ((W - 1) // 2) // 2 + 1
        with torch.no_grad():
            f = m.feature_extraction(torch.zeros(1, 3, H, W))
        assert tuple(f.shape) == (1, 32, H4, W4), (H, W, tuple(f.shape))
    ref, src, K, poses = _small_inputs(128, 128, 1)
    try:
        with torch.no_grad():
            m(ref[:, :127], src[:, :, :127], K, poses)
    except ValueError:
        pass
    else:
        raise AssertionError('H = 127 did not raise ValueError')
    return '129x131 -> 33x33, 130x170 -> 33x43, 143x128 -> 36x32; 127 rows rejected'


@check
def make_case_depth_nontrivial():
    with tempfile.TemporaryDirectory() as td:
        t0 = time.time()
        out = os.path.join(td, 'case')
        import contextlib
        import io
        with contextlib.redirect_stdout(io.StringIO()):
            rc = make_case.main(['--height', '128', '--width', '136', '--labels', '8',
                                 '--views', '2', '--min-depth', '0.5', '--seed', '4',
                                 '--out', out, '--module-prefix'])
        dt = time.time() - t0
        assert rc == 0
        meta = json.load(open(os.path.join(out, 'meta.json')))
        H4, W4 = meta['feature_height'], meta['feature_width']
        assert (H4, W4) == (32, 34) and meta['reference_dtype'] == 'float64'
        ld = lambda n: np.load(os.path.join(out, n))  # noqa: E731
        for n, shp, dt_ in (('ref.npy', (128, 136, 3), np.uint8), ('src1.npy', (128, 136, 3), np.uint8),
                            ('K.npy', (3, 3), np.float64), ('poses.npy', (3, 3, 4), np.float64),
                            ('depth.npy', (128, 136), np.float32),
                            ('cost.npy', (8, 32, 34), np.float32),
                            ('refined.npy', (8, 32, 34), np.float32)):
            a = ld(n)
            assert a.shape == shp and a.dtype == dt_, (n, a.shape, a.dtype)
        depth, cost, refined = ld('depth.npy'), ld('cost.npy'), ld('refined.npy')
        assert np.isfinite(depth).all() and np.isfinite(cost).all() and np.isfinite(refined).all()
        assert depth.std() > 1e-3 * depth.mean(), 'depth is constant'
        assert depth.min() >= 0.5 * 8 / 7 - 1e-4 and depth.max() <= 1e6
        p = np.exp(refined - refined.max(0))
        p /= p.sum(0)
        pmax = p.max(0)
        assert 1.5 / 8 < pmax.mean() < 0.95, 'softmax uniform or saturated: %g' % pmax.mean()
        ref = ld('ref.npy')
        assert ref.std() > 10 and not np.array_equal(ref, ld('src0.npy'))
        # the checkpoint loads (module. prefix) and float32 agrees with the float64 reference
        m = D.load_checkpoint(os.path.join(out, 'checkpoint.pth.tar'), 8, 0.5).float()
        imgs = [D.normalise_image(ld(n)) for n in ('ref.npy', 'src0.npy', 'src1.npy')]
        with torch.no_grad():
            d32, c32, r32 = m(imgs[0], torch.stack(imgs[1:]), torch.from_numpy(ld('K.npy')),
                              torch.from_numpy(ld('poses.npy')))
        rel = (np.abs(d32.numpy() - depth) / depth).max()
        cerr = np.abs(r32.numpy() - refined).max()
        assert rel < 1e-3 and cerr < 1e-2, 'float32 vs float64: depth rel %g, refined %g' % (rel, cerr)
    return ('128x136 L8 2 views in %.1fs: depth %.3f..%.3f, max-prob mean %.2f; '
            'float32 vs float64: depth rel %.1e, refined abs %.1e'
            % (dt, depth.min(), depth.max(), pmax.mean(), rel, cerr))


def main():
    passed = failed = 0
    for fn in CHECKS:
        t0 = time.time()
        try:
            msg = fn()
            passed += 1
            print('PASS %-40s %5.1fs  %s' % (fn.__name__, time.time() - t0, msg or ''))
        except Exception as e:  # noqa: BLE001
            failed += 1
            print('FAIL %-40s %5.1fs  %s: %s' % (fn.__name__, time.time() - t0,
                                                 type(e).__name__, e))
            traceback.print_exc(limit=3)
        sys.stdout.flush()
    print('selftest: %d passed, %d failed' % (passed, failed))
    return 0 if failed == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
