"""A PyTorch definition of the DROID network, written independently of the flax port from DROID's
architecture (tests only, CPU).

Module attribute names and `nn.Sequential` indices reproduce the `droid.pth` keys (with
the 3-output-channel delta/weight heads of the released checkpoint, sliced to 2 on output), so
`DroidNet().state_dict()` prefixed with `module.` is a synthetic `droid.pth`. Layouts are NCHW;
the correlation uses `grid_sample`, an implementation independent of the JAX one.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def _norm(kind: str, ch: int) -> nn.Module:
    return nn.InstanceNorm2d(ch) if kind == "instance" else nn.Identity()


class ResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.norm1, self.norm2 = _norm(norm, cout), _norm(norm, cout)
        self.downsample = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride), _norm(norm, cout))
            if stride != 1
            else None
        )

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = F.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return F.relu(x + y)


class BasicEncoder(nn.Module):
    def __init__(self, output_dim: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 32, 7, stride=2, padding=3)
        self.norm1 = _norm(norm, 32)
        self.layer1 = nn.Sequential(ResBlock(32, 32, 1, norm), ResBlock(32, 32, 1, norm))
        self.layer2 = nn.Sequential(ResBlock(32, 64, 2, norm), ResBlock(64, 64, 1, norm))
        self.layer3 = nn.Sequential(ResBlock(64, 128, 2, norm), ResBlock(128, 128, 1, norm))
        self.conv2 = nn.Conv2d(128, output_dim, 1)

    def forward(self, x):
        x = F.relu(self.norm1(self.conv1(x)))
        return self.conv2(self.layer3(self.layer2(self.layer1(x))))


class ConvGRU(nn.Module):
    def __init__(self, h: int = 128, x: int = 320):
        super().__init__()
        self.convz = nn.Conv2d(h + x, h, 3, padding=1)
        self.convr = nn.Conv2d(h + x, h, 3, padding=1)
        self.convq = nn.Conv2d(h + x, h, 3, padding=1)
        self.w = nn.Conv2d(h, h, 1)
        self.convz_glo = nn.Conv2d(h, h, 1)
        self.convr_glo = nn.Conv2d(h, h, 1)
        self.convq_glo = nn.Conv2d(h, h, 1)

    def forward(self, net, inp, corr, flow):
        x = torch.cat([inp, corr, flow], 1)
        hx = torch.cat([net, x], 1)
        g = (torch.sigmoid(self.w(net)) * net).mean(dim=(2, 3), keepdim=True)
        z = torch.sigmoid(self.convz(hx) + self.convz_glo(g))
        r = torch.sigmoid(self.convr(hx) + self.convr_glo(g))
        q = torch.tanh(self.convq(torch.cat([r * net, x], 1)) + self.convq_glo(g))
        return (1 - z) * net + z * q


class GraphAgg(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(128, 128, 3, padding=1)
        self.conv2 = nn.Conv2d(128, 128, 3, padding=1)
        self.eta = nn.Sequential(nn.Conv2d(128, 1, 3, padding=1), nn.Identity(), nn.Softplus())
        self.upmask = nn.Sequential(nn.Conv2d(128, 8 * 8 * 9, 1))

    def forward(self, net, ii):
        """net [E,128,h,w], ii [E] -> eta [U,h,w], upmask [U,576,h,w] over sorted unique ii."""
        uniq, inv = torch.unique(ii, return_inverse=True)
        a = F.relu(self.conv1(net))
        mean = torch.stack([a[inv == u].mean(0) for u in range(len(uniq))])
        b = F.relu(self.conv2(mean))
        return 0.01 * self.eta(b)[:, 0], self.upmask(b)


class UpdateModule(nn.Module):
    def __init__(self):
        super().__init__()
        self.corr_encoder = nn.Sequential(
            nn.Conv2d(196, 128, 1), nn.ReLU(), nn.Conv2d(128, 128, 3, padding=1), nn.ReLU()
        )
        self.flow_encoder = nn.Sequential(
            nn.Conv2d(4, 128, 7, padding=3), nn.ReLU(), nn.Conv2d(128, 64, 3, padding=1), nn.ReLU()
        )
        self.weight = nn.Sequential(
            nn.Conv2d(128, 128, 3, padding=1), nn.ReLU(), nn.Conv2d(128, 3, 3, padding=1),
            nn.Identity(), nn.Sigmoid(),
        )  # fmt: skip
        self.delta = nn.Sequential(
            nn.Conv2d(128, 128, 3, padding=1), nn.ReLU(), nn.Conv2d(128, 3, 3, padding=1),
            nn.Identity(),
        )  # fmt: skip
        self.gru = ConvGRU()
        self.agg = GraphAgg()

    def forward(self, net, inp, corr, flow, ii):
        net = self.gru(net, inp, self.corr_encoder(corr), self.flow_encoder(flow))
        delta = self.delta(net)[:, :2]
        weight = self.weight(net)[:, :2]
        eta, upmask = self.agg(net, ii)
        return net, delta, weight, eta, upmask


class DroidNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.fnet = BasicEncoder(128, "instance")
        self.cnet = BasicEncoder(256, "none")
        self.update = UpdateModule()


def normalize(images):
    """images [N,3,H,W] RGB in [0,1]."""
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (images - mean) / std


def corr_pyramid(f1, f2, levels: int = 4):
    """f1, f2 [E,C,h,w] -> list of [E*h*w, 1, h_l, w_l]."""
    e, c, h, w = f1.shape
    vol = torch.einsum("ecp,ecq->epq", (f1 / 4).flatten(2), (f2 / 4).flatten(2))
    vol = vol.reshape(e * h * w, 1, h, w)
    out = [vol]
    for _ in range(levels - 1):
        vol = F.avg_pool2d(vol, 2, stride=2)
        out.append(vol)
    return out


def corr_lookup(pyr, coords, radius: int = 3):
    """coords [E,h,w,2] (x,y) -> [E, levels*(2r+1)^2, h, w], x offset slow, y fast."""
    e, h, w, _ = coords.shape
    d = torch.arange(-radius, radius + 1, dtype=coords.dtype)
    ox, oy = torch.meshgrid(d, d, indexing="ij")  # [i, j] = (x offset i, y offset j)
    outs = []
    for lvl, vol in enumerate(pyr):
        hl, wl = vol.shape[-2:]
        c = coords.reshape(-1, 1, 1, 2) / 2**lvl
        gx = c[..., 0] + ox
        gy = c[..., 1] + oy
        grid = torch.stack([2 * gx / (wl - 1) - 1, 2 * gy / (hl - 1) - 1], -1)
        s = F.grid_sample(vol, grid, align_corners=True, padding_mode="zeros")
        outs.append(s.reshape(e, h, w, -1))
    return torch.cat(outs, -1).permute(0, 3, 1, 2)


def cvx_upsample(x, mask):
    """x [N,1,h,w], mask [N,576,h,w] -> [N,8h,8w] (3x3 zero-padded unfold)."""
    n, _, h, w = x.shape
    m = torch.softmax(mask.view(n, 1, 9, 8, 8, h, w), dim=2)
    nb = F.unfold(x, [3, 3], padding=1).view(n, 1, 9, 1, 1, h, w)
    up = (m * nb).sum(2)  # [n,1,8,8,h,w]
    return up.permute(0, 1, 4, 2, 5, 3).reshape(n, 8 * h, 8 * w)
