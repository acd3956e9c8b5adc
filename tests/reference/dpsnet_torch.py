#!/usr/bin/python3
"""PyTorch reference of DPSNet, as specified in docs/dpsnet.md.

Used only by tests and benchmarks (never by the Vulkan runtime).  Run with
Debian's /usr/bin/python3 (torch 1.13 + numpy); the pyenv `python3` on PATH
has no torch.

The module layout reproduces the official checkpoint key names exactly
(PSMNet-style nested nn.Sequential), so `load_checkpoint` reads the released
`dpsnet.pth.tar` as well as the random checkpoints written by
`save_checkpoint`.

Conventions (batch size 1):
  ref_img   (3,H,W) or (1,3,H,W) float, already normalised (v/255-0.5)/0.5, RGB
  src_imgs  (N,3,H,W) float tensor, or a list of (3,H,W)/(1,3,H,W) tensors
  K         (3,3) intrinsics at full resolution (the model divides rows 0,1 by 4)
  poses     (N+1,3,4) world-to-camera [R|t]; poses[0] is the reference
  returns   depth (H,W) from the refined cost, cost (L,H4,W4) initial cost
            (mean over views), refined (L,H4,W4)

The model runs in whatever dtype its parameters have; tests compute the
reference in float64 (`model.double()`) so the reference itself is exact to
~1e-12 relative, and all inputs are converted to the parameter dtype.
"""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

PARAM_COUNT = 4190432       # learned parameters of the released model
STATE_ENTRIES = 435         # state_dict entries including the 71 num_batches_tracked
STATE_ENTRIES_NO_NBT = 364  # ... and without them
MIN_SIZE = 128


# --------------------------------------------------------------------------
# building blocks (names follow PSMNet / DPSNet submodule.py)

def convbn(in_planes, out_planes, kernel_size, stride, pad, dilation):
    padding = dilation if dilation > 1 else pad
    return nn.Sequential(
        nn.Conv2d(in_planes, out_planes, kernel_size=kernel_size, stride=stride,
                  padding=padding, dilation=dilation, bias=False),
        nn.BatchNorm2d(out_planes))


class Conv3d(nn.Conv3d):
    """nn.Conv3d (same parameters and state_dict names).  In float64 the
    stride-1 case is evaluated as a sum over the kernel's depth taps of 2-D
    convolutions batched over depth: mathematically identical and ~1.4x faster
    than the native float64 slow_conv3d on this CPU build (float32 keeps the
    native oneDNN path, which is faster).  The self-test checks both against
    F.conv3d."""

    decompose_float32 = False     # for the self-test only

    def forward(self, x):
        return self._forward(x, x.dtype == torch.float64 or self.decompose_float32)

    def _forward(self, x, decompose):
        kd, kh, kw = self.kernel_size
        if (not decompose or self.stride != (1, 1, 1) or self.dilation != (1, 1, 1) or self.groups != 1
                or self.padding_mode != 'zeros' or self.bias is not None or x.dim() != 5):
            return super().forward(x)
        B, C, Dd, H, W = x.shape
        pd, ph, pw = self.padding
        Do = Dd + 2 * pd - kd + 1
        xp = F.pad(x, (0, 0, 0, 0, pd, pd)).permute(0, 2, 1, 3, 4)   # B, D+2pd, C, H, W
        out = None
        for k in range(kd):
            xs = xp[:, k:k + Do].reshape(B * Do, C, H, W)
            y = F.conv2d(xs, self.weight[:, :, k], None, 1, (ph, pw))
            out = y if out is None else out + y
        O, Ho, Wo = out.shape[1:]
        return out.view(B, Do, O, Ho, Wo).permute(0, 2, 1, 3, 4).contiguous()


def convbn_3d(in_planes, out_planes, kernel_size, stride, pad):
    return nn.Sequential(
        Conv3d(in_planes, out_planes, kernel_size=kernel_size, stride=stride,
                  padding=pad, bias=False),
        nn.BatchNorm3d(out_planes))


def convtext(in_planes, out_planes, kernel_size=3, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(in_planes, out_planes, kernel_size=kernel_size, stride=stride,
                  dilation=dilation, padding=((kernel_size - 1) * dilation) // 2,
                  bias=False),
        nn.LeakyReLU(0.1, inplace=False))


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes, planes, stride, downsample, pad, dilation):
        super().__init__()
        self.conv1 = nn.Sequential(convbn(inplanes, planes, 3, stride, pad, dilation),
                                   nn.ReLU(inplace=False))
        self.conv2 = convbn(planes, planes, 3, 1, pad, dilation)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x):
        out = self.conv2(self.conv1(x))
        if self.downsample is not None:
            x = self.downsample(x)
        return out + x          # no ReLU after the addition


class FeatureExtraction(nn.Module):
    def __init__(self):
        super().__init__()
        self.inplanes = 32
        self.firstconv = nn.Sequential(
            convbn(3, 32, 3, 2, 1, 1), nn.ReLU(inplace=False),
            convbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=False),
            convbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=False))
        self.layer1 = self._make_layer(32, 3, 1, 1, 1)
        self.layer2 = self._make_layer(64, 16, 2, 1, 1)
        self.layer3 = self._make_layer(128, 3, 1, 1, 1)
        self.layer4 = self._make_layer(128, 3, 1, 1, 2)
        self.branch1 = self._branch(32)
        self.branch2 = self._branch(16)
        self.branch3 = self._branch(8)
        self.branch4 = self._branch(4)
        self.lastconv = nn.Sequential(
            convbn(320, 128, 3, 1, 1, 1), nn.ReLU(inplace=False),
            nn.Conv2d(128, 32, kernel_size=1, padding=0, stride=1, bias=False))

    @staticmethod
    def _branch(k):
        return nn.Sequential(nn.AvgPool2d((k, k), stride=(k, k)),
                             convbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=False))

    def _make_layer(self, planes, blocks, stride, pad, dilation):
        downsample = None
        if stride != 1 or self.inplanes != planes:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes, kernel_size=1, stride=stride, bias=False),
                nn.BatchNorm2d(planes))
        layers = [BasicBlock(self.inplanes, planes, stride, downsample, pad, dilation)]
        self.inplanes = planes
        for _ in range(1, blocks):
            layers.append(BasicBlock(self.inplanes, planes, 1, None, pad, dilation))
        return nn.Sequential(*layers)

    def forward(self, x, stats=None):
        out = self.firstconv(x)
        out = self.layer1(out)
        out_raw = self.layer2(out)
        out = self.layer3(out_raw)
        l4 = self.layer4(out)
        size = (l4.size(2), l4.size(3))
        b = []
        for br in (self.branch4, self.branch3, self.branch2, self.branch1):
            y = br(l4)
            b.append(F.interpolate(y, size, mode='bilinear', align_corners=False))
        feat = torch.cat((out_raw, l4, b[0], b[1], b[2], b[3]), 1)
        feat = self.lastconv(feat)
        if stats is not None:
            stats['layer2'] = out_raw
            stats['layer4'] = l4
            stats['feature'] = feat
        return feat


# --------------------------------------------------------------------------
# geometry

def feature_size(n):
    """Output size of the two stride-2 (k3, pad 1) stages: floor((n-1)/2)+1 twice."""
    for _ in range(2):
        n = (n + 2 - 3) // 2 + 1
    return n


def scale_intrinsics(K):
    K4 = K.clone()
    K4[:2, :] = K4[:2, :] / 4.0
    return K4


def relative_pose(P_src, P_ref):
    """T = P_src * inverse(P_ref) (4x4 with [0 0 0 1]); returns R (3x3), t (3)."""
    def to4(P):
        M = torch.eye(4, dtype=P.dtype, device=P.device)
        M[:3, :4] = P
        return M
    T = to4(P_src) @ torch.inverse(to4(P_ref))
    return T[:3, :3], T[:3, 3]


def plane_depths(nlabel, mindepth):
    """d_i = L*dmin/(i+1e-16), i = 0..L-1 (i = 0 is the plane at infinity)."""
    return [nlabel * mindepth / (i + 1e-16) for i in range(nlabel)]


def plane_sweep_warp(src_feat, depths, K4, R, t, K4_src=None):
    """Warp src_feat (C,H4,W4) onto the reference view for each plane depth.

    K4 is the reference view's intrinsics at feature scale, K4_src the source
    view's (default: the same camera). For each integer reference pixel (x,y):
        X = d * inv(K4) [x,y,1]^T ; p = K4_src (R X + t) ; z = max(p.z, 1e-3)
        (u',v') = (p.x/z, p.y/z)
    bilinear sample, align_corners=True, zero padding; if u' not in
    [0,W4-1] or v' not in [0,H4-1] the whole sample is zero.
    Returns (warped (C,L,H4,W4), mask (L,H4,W4) bool, uv (L,H4,W4,2)).
    """
    C, H4, W4 = src_feat.shape
    dt, dev = src_feat.dtype, src_feat.device
    K4 = K4.to(dt)
    K4_src = K4 if K4_src is None else K4_src.to(dt)
    R = R.to(dt)
    t = t.to(dt)
    ys, xs = torch.meshgrid(torch.arange(H4, dtype=dt, device=dev),
                            torch.arange(W4, dtype=dt, device=dev), indexing='ij')
    pix = torch.stack((xs, ys, torch.ones_like(xs)), 0).reshape(3, -1)   # 3 x HW
    rays = torch.inverse(K4) @ pix                                        # 3 x HW
    d = torch.tensor(depths, dtype=dt, device=dev).view(-1, 1, 1)         # L x 1 x 1
    X = d * rays.unsqueeze(0)                                             # L x 3 x HW
    p = K4_src @ (R @ X + t.view(1, 3, 1))                                # L x 3 x HW
    z = p[:, 2].clamp(min=1e-3)
    u = p[:, 0] / z
    v = p[:, 1] / z
    L = d.shape[0]
    u = u.view(L, H4, W4)
    v = v.view(L, H4, W4)
    mask = (u >= 0) & (u <= W4 - 1) & (v >= 0) & (v <= H4 - 1)
    gx = 2.0 * u / (W4 - 1) - 1.0
    gy = 2.0 * v / (H4 - 1) - 1.0
    # keep out-of-range coordinates finite and far outside (their sample is zeroed anyway)
    gx = torch.where(mask, gx, torch.full_like(gx, 2.0))
    gy = torch.where(mask, gy, torch.full_like(gy, 2.0))
    grid = torch.stack((gx, gy), -1)                                      # L x H4 x W4 x 2
    src = src_feat.unsqueeze(0).expand(L, C, H4, W4)
    w = F.grid_sample(src, grid, mode='bilinear', padding_mode='zeros', align_corners=True)
    w = w * mask.unsqueeze(1).to(dt)
    return w.permute(1, 0, 2, 3), mask, torch.stack((u, v), -1)


# --------------------------------------------------------------------------
# the network

class DPSNet(nn.Module):
    def __init__(self, nlabel=64, mindepth=0.5):
        super().__init__()
        self.nlabel = nlabel
        self.mindepth = mindepth
        self.feature_extraction = FeatureExtraction()
        self.convs = nn.Sequential(
            convtext(33, 128, 3, 1, 1),
            convtext(128, 128, 3, 1, 2),
            convtext(128, 128, 3, 1, 4),
            convtext(128, 96, 3, 1, 8),
            convtext(96, 64, 3, 1, 16),
            convtext(64, 32, 3, 1, 1),
            convtext(32, 1, 3, 1, 1))
        self.dres0 = nn.Sequential(convbn_3d(64, 32, 3, 1, 1), nn.ReLU(inplace=False),
                                   convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=False))
        for k in range(1, 5):
            setattr(self, 'dres%d' % k,
                    nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=False),
                                  convbn_3d(32, 32, 3, 1, 1)))
        self.classify = nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=False),
                                      Conv3d(32, 1, kernel_size=3, padding=1, stride=1,
                                                bias=False))
        self.eval()

    def cost_net(self, vol):
        c = self.dres0(vol)
        c = self.dres1(c) + c
        c = self.dres2(c) + c
        c = self.dres3(c) + c
        c = self.dres4(c) + c
        return self.classify(c)

    def forward(self, ref_img, src_imgs, K, poses, stats=None):
        p0 = next(self.parameters())
        dt, dev = p0.dtype, p0.device
        if ref_img.dim() == 3:
            ref_img = ref_img.unsqueeze(0)
        if isinstance(src_imgs, (list, tuple)):
            src_imgs = torch.cat([s if s.dim() == 4 else s.unsqueeze(0) for s in src_imgs], 0)
        elif src_imgs.dim() == 3:
            src_imgs = src_imgs.unsqueeze(0)
        ref_img = ref_img.to(device=dev, dtype=dt)
        src_imgs = src_imgs.to(device=dev, dtype=dt)
        K = torch.as_tensor(K).to(device=dev, dtype=dt)
        poses = torch.as_tensor(poses).to(device=dev, dtype=dt)
        N = src_imgs.shape[0]
        _, _, H, W = ref_img.shape
        if H < MIN_SIZE or W < MIN_SIZE:
            raise ValueError('DPSNet needs H >= %d and W >= %d, got %dx%d'
                             % (MIN_SIZE, MIN_SIZE, H, W))
        if src_imgs.shape[1:] != ref_img.shape[1:]:
            raise ValueError('source images must match the reference size')
        if poses.shape != (N + 1, 3, 4):
            raise ValueError('poses must be (N+1) x 3 x 4, got %s' % (tuple(poses.shape),))
        L = self.nlabel

        fstats = {} if stats is not None else None
        feats = self.feature_extraction(torch.cat((ref_img, src_imgs), 0), fstats)
        ref_feat = feats[0]                      # 32 x H4 x W4
        C, H4, W4 = ref_feat.shape
        assert (H4, W4) == (feature_size(H), feature_size(W))
        # one K for every view, or one per view (reference first)
        Ks = K.unsqueeze(0).expand(N + 1, 3, 3) if K.dim() == 2 else K
        if Ks.shape != (N + 1, 3, 3):
            raise ValueError('K must be 3 x 3 or (N+1) x 3 x 3, got %s' % (tuple(K.shape),))
        K4s = [scale_intrinsics(k) for k in Ks]
        depths = plane_depths(L, self.mindepth)

        cost = torch.zeros(L, H4, W4, dtype=dt, device=dev)
        warped_all = []
        for j in range(N):
            R, t = relative_pose(poses[j + 1], poses[0])
            warped, _, _ = plane_sweep_warp(feats[j + 1], depths, K4s[0], R, t, K4s[j + 1])
            vol = torch.cat((ref_feat.unsqueeze(1).expand(C, L, H4, W4), warped), 0)
            cj = self.cost_net(vol.unsqueeze(0))[0, 0]     # L x H4 x W4
            cost = cost + cj
            if stats is not None:
                warped_all.append(warped)
        cost = cost / N

        # context network, batched over labels
        ctx_in = torch.cat((ref_feat.unsqueeze(0).expand(L, C, H4, W4), cost.unsqueeze(1)), 1)
        refined = self.convs(ctx_in)[:, 0] + cost           # L x H4 x W4

        depth = self.regress(refined, H, W)
        if stats is not None:
            stats.update(fstats)
            stats['warped'] = warped_all
            stats['depth_from_cost'] = self.regress(cost, H, W)
        return depth, cost, refined

    def regress(self, cost, H, W):
        L = self.nlabel
        up = F.interpolate(cost.unsqueeze(0), size=(H, W), mode='bilinear',
                           align_corners=False)[0]          # L x H x W
        prob = F.softmax(up, dim=0)
        idx = torch.arange(L, dtype=up.dtype, device=up.device).view(L, 1, 1)
        e = (prob * idx).sum(0)
        return L * self.mindepth / (e + 1e-16)


def count_parameters(model):
    return sum(p.numel() for p in model.parameters())


# --------------------------------------------------------------------------
# random weights

# Gains chosen so that activations stay O(1) through the 16-block layer2 and the
# final costs spread over a few units across labels (softmax neither one-hot nor
# uniform).  See the report printed by `/usr/bin/python3 dpsnet_torch.py`.
RESIDUAL_GAIN = 0.1      # conv2 of BasicBlocks / second conv of dres1..4
CLASSIFY_GAIN = 1.0
CONTEXT_LAST_GAIN = 1.0


def randomize_weights(model, seed=0):
    """Random conv weights (kaiming-normal-ish) and random non-trivial BN:
    running_mean ~ N(0,0.1), running_var ~ U(0.5,1.5), gamma ~ U(0.5,1.5),
    beta ~ N(0,0.1).  Deterministic for a given seed (CPU generator)."""
    g = torch.Generator().manual_seed(seed)
    residual_convs = set()
    for name, m in model.named_modules():
        if isinstance(m, BasicBlock):
            residual_convs.add(id(m.conv2[0]))
    for k in range(1, 5):
        residual_convs.add(id(getattr(model, 'dres%d' % k)[2][0]))
    with torch.no_grad():
        for name, m in model.named_modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d)):
                w = m.weight
                fan_in = w[0].numel()
                gain = math.sqrt(2.0)
                if id(m) in residual_convs:
                    gain *= RESIDUAL_GAIN
                if m is model.classify[2]:
                    gain = CLASSIFY_GAIN
                if m is model.convs[6][0]:
                    gain = CONTEXT_LAST_GAIN
                std = gain / math.sqrt(fan_in)
                w.copy_(torch.randn(w.shape, generator=g, dtype=torch.float64).mul(std).to(w.dtype))
            elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
                n = m.num_features
                m.running_mean.copy_(torch.randn(n, generator=g, dtype=torch.float64).mul(0.1))
                m.running_var.copy_(torch.rand(n, generator=g, dtype=torch.float64).add(0.5))
                m.weight.copy_(torch.rand(n, generator=g, dtype=torch.float64).add(0.5))
                m.bias.copy_(torch.randn(n, generator=g, dtype=torch.float64).mul(0.1))
    model.eval()
    return model


# --------------------------------------------------------------------------
# checkpoints

def make_state_dict(model, module_prefix=False, drop_num_batches_tracked=False):
    sd = model.state_dict()
    out = {}
    for k, v in sd.items():
        if drop_num_batches_tracked and k.endswith('num_batches_tracked'):
            continue
        out[('module.' + k) if module_prefix else k] = v.detach().clone().float() \
            if v.is_floating_point() else v.detach().clone()
    return out


def save_checkpoint(model, path, zip_format=False, module_prefix=False,
                    drop_num_batches_tracked=False, epoch=0):
    """{'state_dict': ..., 'epoch': epoch}; legacy (pre-1.6, non-zip) format unless
    zip_format.  Weights are stored as float32 like the released checkpoint."""
    ckpt = {'state_dict': make_state_dict(model, module_prefix, drop_num_batches_tracked),
            'epoch': epoch}
    torch.save(ckpt, path, _use_new_zipfile_serialization=bool(zip_format))


def load_checkpoint(path, nlabel=64, mindepth=0.5, map_location='cpu'):
    """Load an official-layout checkpoint (with or without `module.`, with or
    without num_batches_tracked) into a fresh DPSNet in eval mode."""
    ckpt = torch.load(path, map_location=map_location)
    sd = ckpt['state_dict'] if isinstance(ckpt, dict) and 'state_dict' in ckpt else ckpt
    model = DPSNet(nlabel, mindepth)
    clean = {}
    for k, v in sd.items():
        if k.startswith('module.'):
            k = k[len('module.'):]
        if k.endswith('num_batches_tracked'):
            continue
        clean[k] = v
    own = {k for k in model.state_dict() if not k.endswith('num_batches_tracked')}
    missing = own - set(clean)
    unexpected = set(clean) - own
    if missing or unexpected:
        raise KeyError('checkpoint mismatch: missing %s, unexpected %s'
                       % (sorted(missing)[:5], sorted(unexpected)[:5]))
    model.load_state_dict(clean, strict=False)
    model.eval()
    return model


# --------------------------------------------------------------------------
# inputs

def normalise_image(img_u8):
    """uint8 H x W x 3 RGB (numpy) -> float64 tensor 3 x H x W, (v/255-0.5)/0.5."""
    x = torch.from_numpy(img_u8).to(torch.float64).permute(2, 0, 1)
    return (x / 255.0 - 0.5) / 0.5


def _tstats(name, x):
    x = x.detach().double()
    return '%-18s shape=%-18s mean=% .4f std=%.4f min=% .4f max=% .4f' % (
        name, tuple(x.shape), x.mean().item(), x.std().item(), x.min().item(), x.max().item())


def describe(stats, depth, cost, refined, L, mindepth):
    """Human-readable activation statistics (to check nothing explodes/vanishes)."""
    lines = [_tstats('layer2', stats['layer2']), _tstats('layer4', stats['layer4']),
             _tstats('feature', stats['feature'])]
    for j, w in enumerate(stats['warped']):
        lines.append(_tstats('warped[%d]' % j, w))
    lines.append(_tstats('cost', cost))
    lines.append(_tstats('refined', refined))
    lines.append(_tstats('refined - cost', refined - cost))
    for nm, c in (('cost', cost), ('refined', refined)):
        p = F.softmax(c.double(), 0)
        pmax = p.max(0)[0]
        spread = c.double().std(0)
        lines.append('%-18s label-std mean=%.3f  max-prob mean=%.3f min=%.3f max=%.3f (uniform=%.3f)'
                     % (nm + ' softmax', spread.mean().item(), pmax.mean().item(),
                        pmax.min().item(), pmax.max().item(), 1.0 / L))
    e = L * mindepth / depth.double()
    lines.append(_tstats('expected label', e))
    lines.append(_tstats('depth', depth))
    return '\n'.join(lines)


if __name__ == '__main__':
    import time
    torch.set_num_threads(2)
    m = DPSNet(16, 0.5)
    n = count_parameters(m)
    print('parameters:', n, 'expected', PARAM_COUNT)
    print('state entries:', len(m.state_dict()), 'expected', STATE_ENTRIES, '; without num_batches_tracked:',
          sum(1 for k in m.state_dict() if not k.endswith('num_batches_tracked')))
    randomize_weights(m, 0)
    m.double()
    g = torch.Generator().manual_seed(1)
    ref = torch.randn(3, 128, 160, generator=g, dtype=torch.float64).clamp(-1, 1)
    src = torch.randn(1, 3, 128, 160, generator=g, dtype=torch.float64).clamp(-1, 1)
    K = torch.tensor([[128., 0, 80], [0, 128., 64], [0, 0, 1]], dtype=torch.float64)
    poses = torch.zeros(2, 3, 4, dtype=torch.float64)
    poses[:, :, :3] = torch.eye(3)
    poses[1, 0, 3] = 0.2
    st = {}
    t0 = time.time()
    with torch.no_grad():
        d, c, r = m(ref, src, K, poses, stats=st)
    print('forward %.2fs' % (time.time() - t0))
    print(describe(st, d, c, r, 16, 0.5))
