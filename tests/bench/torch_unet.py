#!/usr/bin/env python3
"""torch_unet.py — the PyTorch twin of train/nn/unet.c, for bench_nn's comparison: the same
guided-diffusion UNet (channels, res blocks, attention resolutions and heads, GroupNorm 32,
scale-shift norm, sinusoidal time embedding + MLP, strided-conv downsampling, nearest + conv
upsampling) and the same step (forward + MSE + backward + Adam, lr 1e-4), timed on the CPU with
torch.set_num_threads(--threads). Prints `name: value unit` lines:
    torch_unet_<config>_params: P M
    torch_unet_<config>_step: T ms          (best of --reps steps after one untimed step)
    torch_unet_<config>_maxrss: R MiB       (this process's peak resident memory)
Exits 3 with one line on stderr when torch cannot be imported. Not a test: timing only."""
import argparse
import math
import resource
import sys
import time

try:
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
except Exception as e:  # pragma: no cover - depends on the machine
    print(f"torch_unet: torch unavailable ({e})", file=sys.stderr)
    sys.exit(3)

CONFIGS = {
    # as e3g_unet_config_small / e3g_unet_config_paper in train/nn/unet.c
    "small": dict(in_ch=32, out_ch=32, base=64, mult=[1, 2, 2], nres=2, attn_res=[16, 8],
                  size=64, heads=4, groups=32),
    "paper": dict(in_ch=32, out_ch=32, base=128, mult=[0.5, 1, 2, 2, 4, 4], nres=2,
                  attn_res=[32, 16, 8], size=256, heads=4, groups=32),
}


def timestep_embedding(t, dim):
    half = dim // 2
    f = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    a = t.float()[:, None] * f[None]
    return torch.cat([torch.cos(a), torch.sin(a)], dim=1)


class ResBlock(nn.Module):
    def __init__(self, cin, cout, temb, groups):
        super().__init__()
        self.norm1 = nn.GroupNorm(groups, cin, eps=1e-5)
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1)
        self.emb = nn.Linear(temb, 2 * cout)
        self.norm2 = nn.GroupNorm(groups, cout, eps=1e-5)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        nn.init.zeros_(self.conv2.weight), nn.init.zeros_(self.conv2.bias)
        self.skip = nn.Conv2d(cin, cout, 1) if cin != cout else None

    def forward(self, x, emb_act):
        h = self.conv1(F.silu(self.norm1(x)))
        scale, shift = self.emb(emb_act)[:, :, None, None].chunk(2, dim=1)
        h = self.norm2(h) * (1 + scale) + shift
        h = self.conv2(F.silu(h))
        return (self.skip(x) if self.skip is not None else x) + h


class AttnBlock(nn.Module):
    def __init__(self, ch, heads, groups):
        super().__init__()
        self.heads = heads
        self.norm = nn.GroupNorm(groups, ch, eps=1e-5)
        self.qkv = nn.Conv2d(ch, 3 * ch, 1)
        self.proj = nn.Conv2d(ch, ch, 1)
        nn.init.zeros_(self.proj.weight), nn.init.zeros_(self.proj.bias)

    def forward(self, x):
        n, c, hh, ww = x.shape
        qkv = self.qkv(self.norm(x)).reshape(n, 3, self.heads, c // self.heads, hh * ww)
        q, k, v = qkv[:, 0], qkv[:, 1], qkv[:, 2]          # (n, heads, ch, tokens)
        s = 1.0 / math.sqrt(c // self.heads)
        w = torch.softmax(torch.einsum("nhct,nhcs->nhts", q * s, k), dim=-1)
        a = torch.einsum("nhts,nhcs->nhct", w, v).reshape(n, c, hh, ww)
        return x + self.proj(a)


class UNet(nn.Module):
    def __init__(self, c):
        super().__init__()
        base, nres, G, heads = c["base"], c["nres"], c["groups"], c["heads"]
        temb = 4 * base
        self.base, self.nres = base, nres
        self.time0, self.time2 = nn.Linear(base, temb), nn.Linear(temb, temb)
        ch0 = int(c["mult"][0] * base)
        self.inp = nn.Conv2d(c["in_ch"], ch0, 3, padding=1)
        self.down = nn.ModuleList()
        chans, ch = [ch0], ch0
        nl = len(c["mult"])
        for l in range(nl):
            out = int(c["mult"][l] * base)
            attn = (c["size"] >> l) in c["attn_res"]
            for i in range(nres):
                blk = nn.ModuleDict({"res": ResBlock(ch, out, temb, G)})
                ch = out
                if attn:
                    blk["attn"] = AttnBlock(ch, heads, G)
                chans.append(ch)
                if l + 1 < nl and i == nres - 1:
                    blk["down"] = nn.Conv2d(ch, ch, 3, stride=2, padding=1)
                    chans.append(ch)
                self.down.append(blk)
        self.mid0 = ResBlock(ch, ch, temb, G)
        self.mid_attn = AttnBlock(ch, heads, G)
        self.mid1 = ResBlock(ch, ch, temb, G)
        self.up = nn.ModuleList()
        for l in reversed(range(nl)):
            out = int(c["mult"][l] * base)
            attn = (c["size"] >> l) in c["attn_res"]
            for i in range(nres + 1):
                blk = nn.ModuleDict({"res": ResBlock(ch + chans.pop(), out, temb, G)})
                ch = out
                if attn:
                    blk["attn"] = AttnBlock(ch, heads, G)
                if l > 0 and i == nres:
                    blk["upsample"] = nn.Conv2d(ch, ch, 3, padding=1)
                self.up.append(blk)
        self.out_norm = nn.GroupNorm(G, ch, eps=1e-5)
        self.out_conv = nn.Conv2d(ch, c["out_ch"], 3, padding=1)
        nn.init.zeros_(self.out_conv.weight), nn.init.zeros_(self.out_conv.bias)

    def forward(self, x, t):
        emb = self.time2(F.silu(self.time0(timestep_embedding(t, self.base))))
        emb_act = F.silu(emb)
        h = self.inp(x)
        hs = [h]
        for blk in self.down:
            h = blk["res"](h, emb_act)
            if "attn" in blk:
                h = blk["attn"](h)
            hs.append(h)
            if "down" in blk:
                h = blk["down"](h)
                hs.append(h)
        h = self.mid1(self.mid_attn(self.mid0(h, emb_act)), emb_act)
        for blk in self.up:
            h = blk["res"](torch.cat([h, hs.pop()], dim=1), emb_act)
            if "attn" in blk:
                h = blk["attn"](h)
            if "upsample" in blk:
                h = blk["upsample"](F.interpolate(h, scale_factor=2, mode="nearest"))
        return self.out_conv(F.silu(self.out_norm(h)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", choices=sorted(CONFIGS), default="small")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(1)
    c = CONFIGS[a.config]
    net = UNet(c)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    S, B = c["size"], a.batch
    x = torch.rand(B, c["in_ch"], S, S) - 0.5
    tgt = torch.rand(B, c["out_ch"], S, S) - 0.5
    t = torch.tensor([100 + 200 * n for n in range(B)], dtype=torch.float32)
    best = float("inf")
    for i in range(a.reps + 1):  # step 0 warms up and is not timed
        t0 = time.perf_counter()
        loss = F.mse_loss(net(x, t), tgt)
        opt.zero_grad(set_to_none=False)
        loss.backward()
        opt.step()
        dt = time.perf_counter() - t0
        if i > 0:
            best = min(best, dt)
    params = sum(p.numel() for p in net.parameters())
    name = f"torch_unet_{a.config}"
    print(f"{name}_params: {params * 1e-6:.2f} M")
    print(f"{name}_step: {best * 1e3:.0f} ms")
    print(f"{name}_maxrss: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
