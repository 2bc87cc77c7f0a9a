#!/usr/bin/env python3
"""PyTorch peers of hoi-gpu's PPO: `parity ppo-loss`, `parity gae` cross-checks and the update
benchmark (the peer of `hoi-gpu bench ppo`'s update_s).

  python ppo_torch.py parity --hoi-gpu target/release/hoi-gpu     # loss + gradients, GAE
  python ppo_torch.py bench --envs 16 64                           # update seconds, 2 threads

The actor-critic is the same as hoi_gpu::rl::policy: nn.Sequential(Linear, SiLU, Linear, SiLU,
Linear) for actor and critic, a state-independent log_std; the loss is hoi_gpu::rl::loss's
(clipped surrogate, value MSE, entropy; the bench adds the action-bound term).
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import torch
from torch import nn
from safetensors.torch import load_file, save_file

HALF_LN_2PI = 0.5 * math.log(2 * math.pi)


def mlp(o, hidden, out):
    layers, width = [], o
    for h in hidden:
        layers += [nn.Linear(width, h), nn.SiLU()]
        width = h
    layers.append(nn.Linear(width, out))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    def __init__(self, o, a, hidden, log_std=-2.9):
        super().__init__()
        self.actor = mlp(o, hidden, a)
        self.critic = mlp(o, hidden, 1)
        self.log_std = nn.Parameter(torch.full((a,), log_std))


def ppo_loss(model, obs, actions, old_logp, adv, returns, clip, value_coef, entropy_coef, bound_coef=0.0):
    mean = model.actor(obs)
    value = model.critic(obs).squeeze(-1)
    z = (actions - mean) * torch.exp(-model.log_std)
    logp = (-0.5 * z * z - model.log_std - HALF_LN_2PI).sum(-1)
    ratio = torch.exp(logp - old_logp)
    policy = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
    value_loss = ((value - returns) ** 2).mean()
    entropy = (0.5 + HALF_LN_2PI + model.log_std).sum() * torch.ones(()).to(obs)
    bound = (torch.relu(mean - 1) ** 2 + torch.relu(-1 - mean) ** 2).sum(-1).mean()
    loss = policy + value_coef * value_loss - entropy_coef * entropy + bound_coef * bound
    return loss, policy, value_loss, entropy


def gae(rewards, values, dones, gamma, lam):
    t_steps = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(t_steps)):
        keep = 1.0 - dones[t]
        delta = rewards[t] + gamma * keep * values[t + 1] - values[t]
        last = delta + gamma * lam * keep * last
        adv[t] = last
    return adv, adv + values[:-1]


def report(name, got, want):
    err = (got.double() - want.double()).abs().max().item()
    rel = err / max(want.double().abs().max().item(), 1e-12)
    print(f"{name:<22} max abs {err:.3e}  rel {rel:.3e}")
    return rel


def run(hoi, *args):
    subprocess.run([hoi, *args], check=True, stdout=subprocess.DEVNULL)


def parity(args):
    torch.manual_seed(args.seed)
    n, o, a, h1, h2 = 64, 40, 12, 32, 16
    model = ActorCritic(o, a, [h1, h2], log_std=-0.4).double()
    with torch.no_grad():
        model.log_std.add_(0.2 * torch.randn(a, dtype=torch.float64))
    obs = torch.randn(n, o, dtype=torch.float64)
    with torch.no_grad():
        mean = model.actor(obs)
        actions = mean + 0.5 * torch.randn(n, a, dtype=torch.float64)
        z = (actions - mean) * torch.exp(-model.log_std)
        logp = (-0.5 * z * z - model.log_std - HALF_LN_2PI).sum(-1)
    old_logp = logp - 0.4 * torch.randn(n, dtype=torch.float64)
    adv = torch.randn(n, dtype=torch.float64)
    returns = torch.randn(n, dtype=torch.float64)
    clip, vc, ec = 0.2, 0.5, 0.01
    loss, policy, value, entropy = ppo_loss(model, obs, actions, old_logp, adv, returns, clip, vc, ec)
    loss.backward()
    names = {f"actor.{k}": model.actor[k] for k in (0, 2, 4)} | {f"critic.{k}": model.critic[k] for k in (0, 2, 4)}
    tensors = {"obs": obs, "actions": actions, "old_logp": old_logp, "advantages": adv, "returns": returns, "log_std": model.log_std}
    for k, lin in names.items():
        tensors[f"{k}.weight"], tensors[f"{k}.bias"] = lin.weight, lin.bias
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = os.path.join(tmp, "in.safetensors"), os.path.join(tmp, "out.safetensors")
        save_file({k: v.detach().float().contiguous() for k, v in tensors.items()}, inp, metadata={"clip": str(clip), "value_coef": str(vc), "entropy_coef": str(ec)})
        run(args.hoi_gpu, "parity", "ppo-loss", "--input", inp, "--output", out)
        got = load_file(out)
        for k, v in [("loss", loss), ("policy_loss", policy), ("value_loss", value), ("entropy", entropy)]:
            worst = max(worst, report(k, got[k].reshape(()), v.detach()))
        for k in [n for n in tensors if n.startswith(("actor", "critic", "log_std"))]:
            p = dict(model.named_parameters())[k]
            worst = max(worst, report(f"grad.{k}", got[f"grad.{k}"], p.grad))
        t_steps, envs = 37, 8
        rewards = torch.rand(t_steps, envs, dtype=torch.float64)
        values = torch.randn(t_steps + 1, envs, dtype=torch.float64)
        dones = (torch.rand(t_steps, envs) < 0.1).double()
        adv_ref, ret_ref = gae(rewards, values, dones, 0.99, 0.95)
        save_file({"rewards": rewards.float(), "values": values.float(), "dones": dones.float()}, inp, metadata={"gamma": "0.99", "lambda": "0.95"})
        run(args.hoi_gpu, "parity", "gae", "--input", inp, "--output", out)
        got = load_file(out)
        worst = max(worst, report("gae advantages", got["advantages"], adv_ref))
        worst = max(worst, report("gae returns", got["returns"], ret_ref))
    print(f"worst relative error {worst:.3e}")
    sys.exit(0 if worst <= args.tol else 1)


def bench(args):
    """Times one PPO update (epochs × minibatches of loss, backward, two AdamW steps with
    grad-norm clipping) on the sizes of `hoi-gpu bench ppo`: horizon 32, 4 epochs, minibatch 512,
    obs 1126, actions 69, hidden [256, 128] (defaults of hoi_gpu::rl::train::TrainConfig)."""
    torch.set_num_threads(args.threads)
    o, a = args.obs, 69
    for envs in args.envs:
        samples = envs * args.horizon
        model = ActorCritic(o, a, args.hidden)
        actor_opt = torch.optim.AdamW(list(model.actor.parameters()), lr=2e-4, weight_decay=0.0)
        critic_opt = torch.optim.AdamW(list(model.critic.parameters()), lr=2e-4, weight_decay=0.0)
        obs = torch.randn(samples, o)
        actions = 0.05 * torch.randn(samples, a)
        old_logp = torch.randn(samples)
        adv, returns = torch.randn(samples), torch.randn(samples)
        mb = min(args.minibatch, samples)

        def update():
            for _ in range(args.epochs):
                order = torch.randperm(samples)
                for s in range(0, samples - mb + 1, mb):
                    idx = order[s:s + mb]
                    loss, *_ = ppo_loss(model, obs[idx], actions[idx], old_logp[idx], adv[idx], returns[idx], 0.2, 0.5, 0.0, 10.0)
                    actor_opt.zero_grad(); critic_opt.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(model.actor.parameters(), 1.0)
                    nn.utils.clip_grad_norm_(model.critic.parameters(), 1.0)
                    actor_opt.step(); critic_opt.step()
                    float(loss.detach())

        update()
        times = []
        for _ in range(args.reps):
            t0 = time.perf_counter(); update(); times.append(time.perf_counter() - t0)
        print(json.dumps({"bench": "ppo", "impl": "torch", "envs": envs, "update_s": min(times), "samples_per_update": samples,
                          "epochs": args.epochs, "minibatch": mb, "hidden": args.hidden, "threads": args.threads, "torch": torch.__version__}))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("parity")
    q.add_argument("--hoi-gpu", default="target/release/hoi-gpu")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--tol", type=float, default=1e-3)
    b = sub.add_parser("bench")
    b.add_argument("--envs", type=int, nargs="+", default=[16, 64])
    b.add_argument("--horizon", type=int, default=32)
    b.add_argument("--epochs", type=int, default=4)
    b.add_argument("--minibatch", type=int, default=512)
    b.add_argument("--obs", type=int, default=1126)
    b.add_argument("--hidden", type=int, nargs="+", default=[256, 128])
    b.add_argument("--threads", type=int, default=2)
    b.add_argument("--reps", type=int, default=3)
    args = p.parse_args()
    parity(args) if args.cmd == "parity" else bench(args)


if __name__ == "__main__":
    main()
