#!/usr/bin/env python3
"""PyTorch peer of hoi-gpu's DiT denoiser benchmarks (`hoi-gpu bench kernels`).

The model mirrors `hoi_gpu::nn::dit::DitModel` exactly:
  input Linear(F -> D) + learned positional embedding [T, D];
  c = MLP(sinusoidal(t, 256)) with Linear(256 -> D), SiLU, Linear(D -> D);
  N DiT blocks with adaLN-Zero:
    shift1, scale1, gate1, shift2, scale2, gate2 = split6(ada(silu(c)))
    h = x + gate1 * proj(attn(LN(x) * (1 + scale1) + shift1))
    y = h + gate2 * fc2(gelu_tanh(fc1(LN(h) * (1 + scale2) + shift2)))
    (LN without affine, eps 1e-6; qkv laid out [q | k | v]);
  final: shift, scale = split2(final.ada(silu(c))); final.linear(D -> F)(LN(x) * (1 + scale) + shift).
x0-prediction, L1 loss, AdamW; DDPM ancestral sampling over a cosine schedule.

Prints one JSON object per line in the format of `hoi-gpu bench kernels --json`, with
"impl": "torch". Run with the venv described in benches/peers/README.md.
"""
import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

CONFIGS = {
    "d512": dict(d_model=512, depth=4, n_heads=8, mlp=2048, tokens=25, features=221),
    "d256": dict(d_model=256, depth=4, n_heads=4, mlp=1024, tokens=25, features=221),
}
T_FREQ_DIM = 256


def modulate(x, shift, scale):
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class DitBlock(nn.Module):
    def __init__(self, d, n_heads, mlp):
        super().__init__()
        self.n_heads = n_heads
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.fc1 = nn.Linear(d, mlp)
        self.fc2 = nn.Linear(mlp, d)
        self.ada = nn.Linear(d, 6 * d)

    def attn(self, x):
        b, t, d = x.shape
        hd = d // self.n_heads
        q, k, v = self.qkv(x).split(d, dim=-1)
        q, k, v = (z.reshape(b, t, self.n_heads, hd).transpose(1, 2) for z in (q, k, v))
        w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(hd), dim=-1)
        return self.proj((w @ v).transpose(1, 2).reshape(b, t, d))

    def forward(self, x, c):
        d = x.shape[-1]
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada(F.silu(c)).split(d, dim=-1)
        h = x + gate1.unsqueeze(1) * self.attn(modulate(F.layer_norm(x, (d,), eps=1e-6), shift1, scale1))
        m = self.fc2(F.gelu(self.fc1(modulate(F.layer_norm(h, (d,), eps=1e-6), shift2, scale2)), approximate="tanh"))
        return h + gate2.unsqueeze(1) * m


def timestep_sinusoid(t, dim=T_FREQ_DIM):
    """[cos(t * f_i), sin(t * f_i)] with f_i = 10000^(-i / (dim/2)), as in DiT."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class TimestepEmbedder(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.fc1 = nn.Linear(T_FREQ_DIM, d)
        self.fc2 = nn.Linear(d, d)

    def forward(self, t):
        return self.fc2(F.silu(self.fc1(timestep_sinusoid(t))))


class FinalLayer(nn.Module):
    def __init__(self, d, features):
        super().__init__()
        self.ada = nn.Linear(d, 2 * d)
        self.linear = nn.Linear(d, features)


class DitModel(nn.Module):
    """Parameter names equal hoi-gpu's (in_proj, pos_emb, t_embed.fc1, blocks.0.qkv, final.ada, ...)."""

    def __init__(self, d_model, depth, n_heads, mlp, tokens, features):
        super().__init__()
        d = d_model
        self.in_proj = nn.Linear(features, d)
        self.pos_emb = nn.Parameter(torch.randn(tokens, d) * 0.02)
        self.t_embed = TimestepEmbedder(d)
        self.blocks = nn.ModuleList([DitBlock(d, n_heads, mlp) for _ in range(depth)])
        self.final = FinalLayer(d, features)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        for lin in (self.t_embed.fc1, self.t_embed.fc2):
            nn.init.normal_(lin.weight, std=0.02)
        for lin in [b.ada for b in self.blocks] + [self.final.ada]:
            nn.init.zeros_(lin.weight)

    def forward(self, x, t):
        d = self.pos_emb.shape[-1]
        c = self.t_embed(t)
        h = self.in_proj(x) + self.pos_emb
        for blk in self.blocks:
            h = blk(h, c)
        shift, scale = self.final.ada(F.silu(c)).split(d, dim=-1)
        return self.final.linear(modulate(F.layer_norm(h, (d,), eps=1e-6), shift, scale))


def cosine_schedule(steps, s=0.008):
    """Betas of Nichol & Dhariwal's cosine schedule (clipped at 0.999) and derived DDPM terms."""
    f = lambda i: math.cos((i / steps + s) / (1 + s) * math.pi / 2) ** 2
    betas = torch.tensor([min(1 - f(i + 1) / f(i), 0.999) for i in range(steps)], dtype=torch.float64)
    alphas = 1 - betas
    acp = torch.cumprod(alphas, 0)
    acp_prev = torch.cat([torch.ones(1, dtype=torch.float64), acp[:-1]])
    post_var = betas * (1 - acp_prev) / (1 - acp)
    c_x0 = betas * acp_prev.sqrt() / (1 - acp)
    c_xt = (1 - acp_prev) * alphas.sqrt() / (1 - acp)
    return {k: v.float() for k, v in dict(acp=acp, post_var=post_var, c_x0=c_x0, c_xt=c_xt).items()}


def train_step(model, opt, sched, x0):
    t = torch.randint(0, len(sched["acp"]), (x0.shape[0],))
    noise = torch.randn_like(x0)
    a = sched["acp"][t].view(-1, 1, 1)
    xt = a.sqrt() * x0 + (1 - a).sqrt() * noise
    loss = (model(xt, t) - x0).abs().mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss


@torch.no_grad()
def sample(model, sched, batch, tokens, features, steps):
    x = torch.randn(batch, tokens, features)
    for i in reversed(range(steps)):
        t = torch.full((batch,), i, dtype=torch.long)
        x0 = model(x, t)
        mean = sched["c_x0"][i] * x0 + sched["c_xt"][i] * x
        x = mean + sched["post_var"][i].sqrt() * torch.randn_like(x) if i > 0 else mean
    return x


def emit(line):
    print(json.dumps(line), flush=True)


def bench_config(name, cfg, args):
    adapter = f"torch {torch.__version__} cpu, {torch.get_num_threads()} threads"
    model = DitModel(**cfg)
    sched = cosine_schedule(args.steps)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.0)
    x0 = torch.randn(args.train_batch, cfg["tokens"], cfg["features"])
    for _ in range(args.warmup):
        train_step(model, opt, sched, x0)
    start = time.perf_counter()
    for _ in range(args.train_iters):
        train_step(model, opt, sched, x0)
    dt = (time.perf_counter() - start) / args.train_iters
    emit(dict(bench="dit_train", impl="torch", adapter=adapter, config=name, batch=args.train_batch,
              timed_steps=args.train_iters, s_per_step=dt, windows_per_s=args.train_batch / dt))
    model.eval()
    for batch in (1, 32):
        timed = args.steps if batch == 1 else args.sample_steps_b32
        sample(model, sched, batch, cfg["tokens"], cfg["features"], 2)
        start = time.perf_counter()
        sample(model, cosine_schedule(timed), batch, cfg["tokens"], cfg["features"], timed)
        dt = (time.perf_counter() - start) * args.steps / timed
        note = "" if timed == args.steps else f"timed {timed} steps, scaled to {args.steps}"
        emit(dict(bench="dit_sample", impl="torch", adapter=adapter, config=name, batch=batch,
                  steps=args.steps, timed_steps=timed, s_per_window=dt / batch, s_per_loop=dt, note=note))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--configs", default="d512,d256")
    p.add_argument("--train-batch", type=int, default=32)
    p.add_argument("--train-iters", type=int, default=10)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--steps", type=int, default=200, help="DDPM steps of the sampling loop")
    p.add_argument("--sample-steps-b32", type=int, default=200,
                   help="steps actually timed at batch 32 (the figure is scaled to --steps)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    for name in args.configs.split(","):
        bench_config(name, CONFIGS[name], args)


if __name__ == "__main__":
    main()
