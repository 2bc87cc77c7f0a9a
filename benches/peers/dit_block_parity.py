#!/usr/bin/env python3
"""Cross-check `hoi-gpu parity dit-block` against PyTorch autograd.

Builds a random DiT block (adaLN-Zero, the same semantics as dit_torch.DitBlock, but with a
non-zero `ada` layer so the gates matter), random inputs x [B,T,D], c [B,D] and an upstream
gradient gy [B,T,D]; writes IN.safetensors in the parity format (`n_heads` in the metadata), runs
hoi-gpu, and prints the max abs / max rel error of `y` and every `grad.*` against PyTorch.
Exit status 1 when any relative error exceeds --tol.
"""
import argparse
import os
import subprocess
import sys
import tempfile

import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dit_torch import DitBlock  # noqa: E402

WEIGHTS = ["qkv", "proj", "fc1", "fc2", "ada"]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hoi-gpu", default="target/release/hoi-gpu", help="path of the hoi-gpu binary")
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--tokens", type=int, default=25)
    p.add_argument("--d-model", type=int, default=64)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--mlp", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tol", type=float, default=1e-3, help="max allowed relative error (to max |ref|)")
    p.add_argument("--keep", help="folder to keep IN/OUT.safetensors in")
    args = p.parse_args()

    torch.manual_seed(args.seed)
    b, t, d = args.batch, args.tokens, args.d_model
    block = DitBlock(d, args.heads, args.mlp).double()
    with torch.no_grad():
        for name in WEIGHTS:
            lin = getattr(block, name)
            lin.weight.normal_(0, 1 / d**0.5)
            lin.bias.normal_(0, 0.1)
    x = torch.randn(b, t, d, dtype=torch.float64, requires_grad=True)
    c = torch.randn(b, d, dtype=torch.float64, requires_grad=True)
    gy = torch.randn(b, t, d, dtype=torch.float64)
    y = block(x, c)
    (y * gy).sum().backward()

    tensors = {"x": x, "c": c, "gy": gy}
    for name in WEIGHTS:
        lin = getattr(block, name)
        tensors[f"{name}.weight"] = lin.weight
        tensors[f"{name}.bias"] = lin.bias
    reference = {"y": y, "grad.x": x.grad, "grad.c": c.grad}
    for name in WEIGHTS:
        lin = getattr(block, name)
        reference[f"grad.{name}.weight"] = lin.weight.grad
        reference[f"grad.{name}.bias"] = lin.bias.grad

    folder = args.keep or tempfile.mkdtemp(prefix="dit_parity_")
    os.makedirs(folder, exist_ok=True)
    inp, out = os.path.join(folder, "IN.safetensors"), os.path.join(folder, "OUT.safetensors")
    save_file({k: v.detach().float().contiguous() for k, v in tensors.items()}, inp,
              metadata={"n_heads": str(args.heads)})
    subprocess.run([args.hoi_gpu, "parity", "dit-block", "--input", inp, "--output", out], check=True)
    ours = load_file(out)

    worst = 0.0
    print(f"{'tensor':<20} {'shape':<16} {'max abs err':>12} {'max rel err':>12}")
    for name, ref in reference.items():
        if name not in ours:
            print(f"{name:<20} missing from {out}")
            worst = float("inf")
            continue
        ref = ref.detach()
        got = ours[name].double()
        if tuple(got.shape) != tuple(ref.shape):
            print(f"{name:<20} shape {tuple(got.shape)} but PyTorch has {tuple(ref.shape)}")
            worst = float("inf")
            continue
        abs_err = (got - ref).abs().max().item()
        rel_err = abs_err / max(ref.abs().max().item(), 1e-12)
        worst = max(worst, rel_err)
        print(f"{name:<20} {str(tuple(ref.shape)):<16} {abs_err:>12.3e} {rel_err:>12.3e}")
    print(f"worst relative error {worst:.3e} (tolerance {args.tol:.1e}); files in {folder}")
    sys.exit(0 if worst <= args.tol else 1)


if __name__ == "__main__":
    main()
