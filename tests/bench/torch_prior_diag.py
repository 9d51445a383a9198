#!/usr/bin/env python3
"""torch_prior_diag.py — a diagnosis of the diffusion prior, not a test and not part of the build:
the PyTorch twin of the prior (torch_unet.py's UNet, the reference's v-loss and DDIM) trained on a
finished run's fitted codes, to tell whether what e3g-train's prior learns in a budget is a bug
of ours or the budget. Needs /usr/bin/python3 with numpy and torch.

    /usr/bin/python3 tests/bench/torch_prior_diag.py --train work/train [--steps 600]
        [--variant plain|std|geo_mean|blur|center|blur_center] [--snr-power 0.5] [--pos 0]

It reads train/codes.npz (the raw codes) and train/model.npz (code.running: the normalised tanh's
statistics), activates the codes as e3g-train does, optionally changes them (--variant):
  std          the activation's statistics from the codes themselves (std 0.5, as the normalised
               tanh aims at once its running variance has caught up)
  geo_mean     std, and the geometry half (first C/2 channels) replaced by its mean over subjects
  blur         std, and every channel blurred (Gaussian, sigma 1.5 texels), rescaled to std 0.47
  center       std, minus the per-texel mean over subjects ([train] prior_center)
  blur_center  blur, then center
then trains the default config's UNet (base 32, mult 0.5 1 2 2, attention at 16, 4 heads, 16
groups; --pos N adds N fixed positional input planes) with Adam (--lr, 1e-3) on batches of 4, the
loss weighted by SNR^p (1 - abar) (--snr-power; the reference's 0.5), samples 4 codes by DDIM
(50 steps, eta 0, x0 clamped) and prints `name: value unit` lines:
    diag_loss_<step>: L          (mean loss of the last 50 steps, every 50 steps)
    diag_sample_std: S           (the samples' std; the data's is diag_data_std)
    diag_sample_neighbour_ratio: R (var of horizontal neighbour differences / var: 2 = white noise)
    diag_v_mse_t<t>: M  diag_gauss_t<t>: G  diag_zero_t<t>: Z
                                 (the trained UNet's v error at timestep t against the per-texel
                                  Gaussian denoiser's and predicting zero)."""
import argparse
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_unet import UNet  # noqa: E402


def activated_codes(train, own_stats):
    raw = np.load(os.path.join(train, "codes.npz"))["code"].astype(np.float64)
    rm, rv = np.load(os.path.join(train, "model.npz"))["code.running"].astype(np.float64)
    if own_stats:
        rm, rv = raw.mean(), raw.var()
    s = 0.5 / (np.sqrt(rv) + 1e-5)
    return 2 * np.tanh((s * raw - rm * s) / 2)


def blur(c, sigma=1.5):
    k = np.exp(-0.5 * (np.arange(-4, 5) / sigma) ** 2)
    k = torch.tensor(k / k.sum())
    n, ch, h, w = c.shape
    t = F.pad(torch.tensor(c).reshape(-1, 1, h, w), (4, 4, 4, 4), mode="replicate")
    t = F.conv2d(t, (k[:, None] * k[None, :])[None, None]).reshape(c.shape).numpy()
    return t / t.std() * 0.47


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", required=True)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--variant", default="plain",
                    choices=["plain", "std", "geo_mean", "blur", "center", "blur_center"])
    ap.add_argument("--snr-power", type=float, default=0.5)
    ap.add_argument("--pos", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    c = activated_codes(a.train, a.variant != "plain")
    half = c.shape[1] // 2
    if a.variant == "geo_mean":
        c[:, :half] = c[:, :half].mean(0, keepdims=True)
    if a.variant in ("blur", "blur_center"):
        c = blur(c)
    if a.variant in ("center", "blur_center"):
        c = c - c.mean(0)
    X = torch.tensor(c, dtype=torch.float32)
    N, C, H, W = X.shape
    print(f"diag_data_std: {X.std().item():.4f}")
    unet = UNet(dict(in_ch=C + a.pos, out_ch=C, base=32, mult=[0.5, 1, 2, 2], nres=2,
                     attn_res=[16], size=H, heads=4, groups=16))
    planes = None
    if a.pos:
        yy, xx = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
        fr = [yy, xx] + [torch.sin(math.pi * (k + 1) * z) for k in range(a.pos) for z in (yy, xx)]
        planes = torch.stack(fr[:a.pos])[None]

    def net(x, t):
        if planes is not None:
            x = torch.cat([x, planes.expand(x.shape[0], -1, -1, -1)], 1)
        return unet(x, t)

    opt = torch.optim.Adam(unet.parameters(), lr=a.lr)
    ab = torch.cumprod(1 - torch.linspace(1e-4, 2e-2, 1000, dtype=torch.float64), 0)
    g = torch.Generator().manual_seed(0)
    hist, t0 = [], time.time()
    for it in range(a.steps):
        x0 = X[torch.randperm(N, generator=g)[:4]]
        t = torch.randint(0, 1000, (x0.shape[0],), generator=g)
        e = torch.randn(x0.shape, generator=g)
        s = ab[t].float().sqrt()[:, None, None, None]
        q = (1 - ab[t]).float().sqrt()[:, None, None, None]
        w = (ab[t] ** a.snr_power * (1 - ab[t]) ** (1 - a.snr_power)).float()
        loss = (10 * w * ((net(s * x0 + q * e, t.float()) - (s * e - q * x0)) ** 2)
                .mean(dim=(1, 2, 3))).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        hist.append(loss.item())
        if (it + 1) % 50 == 0:
            print(f"diag_loss_{it + 1}: {np.mean(hist[-50:]):.4f}  # {time.time() - t0:.0f} s",
                  flush=True)
    with torch.no_grad():
        xs = torch.randn(4, C, H, W, generator=torch.Generator().manual_seed(1))
        ts = list(range(999, -1, -20))
        for i, t in enumerate(ts):
            a_t, a_p = ab[t].item(), ab[ts[i + 1]].item() if i + 1 < len(ts) else 1.0
            x0h = (math.sqrt(a_t) * xs - math.sqrt(1 - a_t) * net(xs, torch.full((4,), float(t))))
            x0h = x0h.clamp(-2, 2)
            eh = (xs - math.sqrt(a_t) * x0h) / math.sqrt(1 - a_t)
            xs = math.sqrt(a_p) * x0h + math.sqrt(1 - a_p) * eh
        S = xs.numpy()
        d = S[:, :, :, 1:] - S[:, :, :, :-1]
        print(f"diag_sample_std: {S.std():.4f}")
        print(f"diag_sample_neighbour_ratio: {d.var() / S.var():.4f}")
        var = c.var(0)
        for t in [20, 100, 300, 500, 700, 900, 990]:
            A = ab[t].item()
            e = torch.randn(X.shape, generator=g)
            xt = math.sqrt(A) * X + math.sqrt(1 - A) * e
            v = math.sqrt(A) * e - math.sqrt(1 - A) * X
            err = ((net(xt, torch.full((N,), float(t))) - v) ** 2).mean().item()
            print(f"diag_v_mse_t{t}: {err:.4f}")
            print(f"diag_gauss_t{t}: {np.mean(var / (A * var + 1 - A)):.4f}")
            print(f"diag_zero_t{t}: {np.mean(A + (1 - A) * c ** 2):.4f}")


if __name__ == "__main__":
    main()
