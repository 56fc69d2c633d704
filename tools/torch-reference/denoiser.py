"""PyTorch eager replica of covsim's 3D-CovDiffusion denoiser (src/policy/denoiser), for the
reference benchmark `covsim bench policy --torch PYTHON`. It loads a covsim model folder
(config.json, model.safetensors) with strict name and shape checks, and times on a batch
written by covsim the same work covsim times: training steps (forward, loss, backward, AdamW,
EMA) and denoiser calls at batch 1 and batched. It prints one JSON object.

Usage (covsim runs it; by hand only for debugging):
    python denoiser.py --model models/covdiff --batch FILE --threads 2 --train-steps 10 --calls 100 --batched 32
"""

import argparse
import json
import math
import os
import sys
import time


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="covsim model folder (config.json, model.safetensors)")
    p.add_argument("--batch", required=True, help="safetensors batch written by covsim bench policy")
    p.add_argument("--threads", type=int, required=True)
    p.add_argument("--train-steps", type=int, default=10)
    p.add_argument("--calls", type=int, default=100, help="batch-1 denoiser calls")
    p.add_argument("--batched", type=int, default=32, help="batch of the batched denoiser calls")
    p.add_argument("--batched-calls", type=int, default=20)
    return p.parse_args()


args = parse_args()
# Thread pools are fixed at import: set them before torch loads.
for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(args.threads)

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import load_file  # noqa: E402

torch.set_num_threads(args.threads)
torch.set_num_interop_threads(1)
TOKEN_DIM = 28


class PointNet(nn.Module):
    def __init__(self, widths, out_dim):
        super().__init__()
        width = 3
        for i, w in enumerate(widths):
            setattr(self, f"layer{i}", nn.Linear(width, w))
            setattr(self, f"norm{i}", nn.LayerNorm(w, eps=1e-5))
            width = w
        self.count = len(widths)
        self.projection = nn.Linear(width, out_dim)
        self.out_norm = nn.LayerNorm(out_dim, eps=1e-5)

    def forward(self, points):
        x = points
        for i in range(self.count):
            x = F.relu(getattr(self, f"norm{i}")(getattr(self, f"layer{i}")(x)))
        return self.out_norm(self.projection(x.max(dim=1).values))


class History(nn.Module):
    def __init__(self, hidden, out):
        super().__init__()
        self.hidden = nn.Linear(TOKEN_DIM, hidden)
        self.out = nn.Linear(hidden, out)

    def forward(self, h):
        return self.out(F.relu(self.hidden(h)))


class Step(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.dim = dim
        self.first = nn.Linear(dim, 4 * dim)
        self.second = nn.Linear(4 * dim, dim)

    def forward(self, t):
        half = self.dim // 2
        scale = math.log(10000.0) / max(half - 1.0, 1.0)
        freqs = torch.exp(-torch.arange(half, dtype=torch.float64) * scale).float()
        args = t[:, None] * freqs[None, :]
        return self.second(F.mish(self.first(torch.cat([args.sin(), args.cos()], dim=1))))


class ConvBlock(nn.Module):
    def __init__(self, i, o, k, groups):
        super().__init__()
        self.conv = nn.Conv1d(i, o, k, padding=k // 2)
        self.norm = nn.GroupNorm(groups, o, eps=1e-5)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class Residual(nn.Module):
    def __init__(self, i, o, cond, k, groups):
        super().__init__()
        self.first = ConvBlock(i, o, k, groups)
        self.second = ConvBlock(o, o, k, groups)
        self.film = nn.Linear(cond, 2 * o)
        self.residual = nn.Conv1d(i, o, 1) if i != o else None
        self.channels = o

    def forward(self, x, mish_cond):
        h = self.first(x)
        f = self.film(mish_cond).unsqueeze(-1)
        h = self.second(h * f[:, : self.channels] + f[:, self.channels :])
        return h + (self.residual(x) if self.residual is not None else x)


class Level(nn.Module):
    def __init__(self, blocks, resample_name=None, resample=None):
        super().__init__()
        self.block0, self.block1 = blocks
        self.resample_name = resample_name
        if resample is not None:
            setattr(self, resample_name, resample)

    def resample(self):
        return getattr(self, self.resample_name) if self.resample_name else None


class Unet(nn.Module):
    def __init__(self, c, cond):
        super().__init__()
        widths, k, g = c["unet_widths"], c["kernel"], c["groups"]
        levels = len(widths)
        self.down_names, self.up_names = [], []
        inp = TOKEN_DIM
        for i, w in enumerate(widths):
            last = i + 1 == levels
            lvl = Level(
                (Residual(inp, w, cond, k, g), Residual(w, w, cond, k, g)),
                None if last else "downsample",
                None if last else nn.Conv1d(w, w, 3, stride=2, padding=1),
            )
            setattr(self, f"down{i}", lvl)
            self.down_names.append(f"down{i}")
            inp = w
        top = widths[-1]
        self.mid0 = Residual(top, top, cond, k, g)
        self.mid1 = Residual(top, top, cond, k, g)
        for i in reversed(range(levels - 1)):
            w, above = widths[i], widths[i + 1]
            lvl = Level(
                (Residual(2 * above, w, cond, k, g), Residual(w, w, cond, k, g)),
                "upsample",
                nn.Conv1d(w, w, 3, padding=1),
            )
            setattr(self, f"up{i}", lvl)
            self.up_names.append(f"up{i}")
        self.head = ConvBlock(widths[0], widths[0], k, g)
        self.out = nn.Conv1d(widths[0], TOKEN_DIM, 1)

    def forward(self, x, cond):
        mc = F.mish(cond)
        h, skips = x, []
        for name in self.down_names:
            lvl = getattr(self, name)
            h = lvl.block1(lvl.block0(h, mc), mc)
            skips.append(h)
            if lvl.resample() is not None:
                h = lvl.resample()(h)
        h = self.mid1(self.mid0(h, mc), mc)
        for name in self.up_names:
            lvl = getattr(self, name)
            h = torch.cat([h, skips.pop()], dim=1)
            h = lvl.block1(lvl.block0(h, mc), mc)
            h = lvl.resample()(F.interpolate(h, scale_factor=2, mode="nearest"))
        return self.out(self.head(h))


class Denoiser(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.geometry = PointNet(c["pointnet_widths"], c["geometry_dim"])
        self.history = History(c["history_hidden"], c["history_dim"]) if c["use_history"] else None
        self.step = Step(c["step_embed_dim"])
        cond = c["step_embed_dim"] + c["geometry_dim"] + (c["history_dim"] if c["use_history"] else 0)
        self.unet = Unet(c, cond)

    def forward(self, x, t, geometry, history):
        parts = [self.step(t), geometry]
        if self.history is not None:
            parts.append(self.history(history))
        return self.unet(x, torch.cat(parts, dim=1))


def cosine_alphas_cumprod(steps):
    def alpha_bar(t):
        return math.cos((t / steps + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = [min(1 - alpha_bar(i + 1) / alpha_bar(i), 0.999) for i in range(steps)]
    out, prod = [], 1.0
    for b in betas:
        prod *= 1 - b
        out.append(prod)
    return torch.tensor(out, dtype=torch.float32)


def main():
    config = json.load(open(os.path.join(args.model, "config.json")))
    model = Denoiser(config)
    state = load_file(os.path.join(args.model, "model.safetensors"))
    model.load_state_dict(state, strict=True)
    params = sum(p.numel() for p in model.parameters())
    batch = load_file(args.batch)
    points, part_of_chunk = batch["points"], batch["part_of_chunk"].long()
    history, noisy, steps, clean = batch["history"], batch["noisy"], batch["steps"], batch["clean"]

    # The same work: covsim's output and loss on this batch with these weights.
    model.eval()
    with torch.no_grad():
        geometry = model.geometry(points)[part_of_chunk]
        out = model(noisy, steps, geometry, history)
    target = clean if config["prediction"] == "sample" else batch["noise"]
    loss = float(((out - target) ** 2).mean())
    max_diff = float((out - batch["covsim_output"]).abs().max())

    # Training steps at this batch: fresh noise and steps each time, as covsim draws them.
    model.train()
    ab = cosine_alphas_cumprod(config["diffusion_steps"])
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4, weight_decay=1e-6, betas=(0.9, 0.999), eps=1e-8)
    plist = list(model.parameters())
    ema = [p.detach().clone() for p in plist]

    def train_step(i):
        t = torch.randint(0, config["diffusion_steps"], (clean.shape[0],))
        noise = torch.randn_like(clean)
        a = ab[t].sqrt()[:, None, None]
        b = (1 - ab[t]).sqrt()[:, None, None]
        x_t = a * clean + b * noise
        g = model.geometry(points)[part_of_chunk]
        o = model(x_t, t.float(), g, history)
        l = ((o - (clean if config["prediction"] == "sample" else noise)) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        l.backward()
        opt.step()
        d = min(0.999, (1 + i) / (10 + i))
        with torch.no_grad():
            torch._foreach_mul_(ema, d)
            torch._foreach_add_(ema, [p.detach() for p in plist], alpha=1 - d)

    train_step(0)  # warm-up
    started = time.perf_counter()
    for i in range(args.train_steps):
        train_step(i + 1)
    train_s = (time.perf_counter() - started) / args.train_steps

    model.eval()

    def time_calls(n, calls):
        x = noisy[:1].repeat(n, 1, 1)
        t = torch.full((n,), 50.0)
        g = torch.zeros(n, config["geometry_dim"])
        h = torch.zeros(n, TOKEN_DIM)
        with torch.inference_mode():
            model(x, t, g, h)
            started = time.perf_counter()
            for _ in range(calls):
                model(x, t, g, h)
        return (time.perf_counter() - started) / calls * 1e3

    call1 = time_calls(1, args.calls)
    calln = time_calls(args.batched, args.batched_calls)
    json.dump(
        {
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "parameters": params,
            "loss": loss,
            "max_output_diff": max_diff,
            "train_step_s": train_s,
            "call_batch1_ms": call1,
            "call_batched_ms": calln,
        },
        sys.stdout,
    )
    print()


main()
