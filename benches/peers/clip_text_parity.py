#!/usr/bin/env python3
"""Cross-check `hoi-gpu text embed` against the `transformers` CLIP text tower.

Without --clip, builds a random-weight CLIP model of its own (no download; --size tiny, the
default, or b32 for the text tower sizes of openai/clip-vit-base-patch32): a byte-level
BPE vocabulary learned from a few interaction prompts (the 512 byte symbols, a couple of hundred
merges, the two special tokens; real words tokenise into several pieces), a CLIPModel with a tiny
text and vision tower whose every text parameter is random (LayerNorm gains and all biases
included), saved as a CLIP folder in the layout of `openai/clip-vit-base-patch32`
(config.json, model.safetensors, vocab.json, merges.txt). With --clip DIR, uses that folder (e.g.
a real local CLIP copy) instead.

Then tokenises the prompts with `transformers.CLIPTokenizer`, computes
`CLIPModel.get_text_features` in float64 on the stored float32 weights, runs
`hoi-gpu text embed --json` on the same prompts, and prints token agreement and the embedding
error (max |ours - ref| / max |ref| per prompt). Exit status 1 on any token mismatch or a relative
error above --tol. --write-fixture DIR also writes DIR/expected.json (prompts, tokens, embeddings)
next to the model, which is how tests/fixtures/clip_tiny was made.
"""
import argparse
import collections
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import torch

PROMPTS = [
    "Lift the large box and carry it to the table.",
    "A person pushes the white chair, then rotates it!",
    "  pick   UP\tthe Mop  ",
    "don't drop the suitcase's handle; it's 3.5 kg (approx.)",
    "Café naïve façade — ünïcödé 日本語 😀",
    "Cafe\u0301 in NFD",
    "carry the monitor <|endoftext|> and more",
    "",
    "walk to the floorlamp, " * 20 + "then put it down",
]

# Text the vocabulary's merges are learned from.
CORPUS = [
    "lift the large box", "lift the small box", "carry the plastic box", "push the large table",
    "pull the small table", "rotate the wood chair", "push the white chair", "carry the suitcase",
    "carry the trash can", "lift the monitor", "carry the floor lamp", "carry the clothes stand",
    "carry the tripod", "carry the mop", "carry the vacuum", "put it down and step back",
    "walk to the object", "a person picks up the box with both hands", "then turns it in place",
]


def bytes_to_unicode():
    """GPT-2's byte table: printable Latin-1 bytes stand for themselves, the rest from U+0100."""
    bs = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1)) + list(range(ord("®"), ord("ÿ") + 1))
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return dict(zip(bs, [chr(c) for c in cs]))


def learn_bpe(corpus, n_merges):
    """Plain BPE training on words ending in </w>: repeatedly merge the most frequent pair."""
    table = bytes_to_unicode()
    words = collections.Counter()
    for line in corpus:
        for w in line.lower().split():
            symbols = [table[b] for b in w.encode("utf-8")]
            symbols[-1] += "</w>"
            words[tuple(symbols)] += 1
    merges = []
    for _ in range(n_merges):
        pairs = collections.Counter()
        for w, c in words.items():
            for a, b in zip(w, w[1:]):
                pairs[(a, b)] += c
        if not pairs:
            break
        best = max(pairs.items(), key=lambda kv: (kv[1], kv[0]))[0]
        merges.append(best)
        merged = collections.Counter()
        for w, c in words.items():
            out, i = [], 0
            while i < len(w):
                if i + 1 < len(w) and (w[i], w[i + 1]) == best:
                    out.append(w[i] + w[i + 1])
                    i += 2
                else:
                    out.append(w[i])
                    i += 1
            merged[tuple(out)] += c
        words = merged
    return merges


def write_vocab(folder, merges):
    """vocab.json in CLIP's order: bytes, bytes + </w>, merge results, the special tokens."""
    base = list(bytes_to_unicode().values())
    tokens = base + [b + "</w>" for b in base] + ["".join(m) for m in merges] + ["<|startoftext|>", "<|endoftext|>"]
    vocab = {}
    for t in tokens:
        vocab.setdefault(t, len(vocab))
    with open(os.path.join(folder, "vocab.json"), "w", encoding="utf-8") as f:
        json.dump(vocab, f, ensure_ascii=False)
    with open(os.path.join(folder, "merges.txt"), "w", encoding="utf-8") as f:
        f.write("#version: 0.2\n")
        for a, b in merges:
            f.write(f"{a} {b}\n")
    return vocab


# Text tower sizes: the test fixture's, and those of openai/clip-vit-base-patch32 (for timing and
# parity at full depth; our small vocabulary, the real table size).
SIZES = {
    "tiny": dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4, projection_dim=24),
    "b32": dict(hidden_size=512, intermediate_size=2048, num_hidden_layers=12, num_attention_heads=8, projection_dim=512,
                vocab_size=49408),
}


def make_random_clip(folder, seed, size, hidden_act):
    """A random CLIPModel with a text tower of `size` saved as a CLIP folder."""
    from transformers import CLIPConfig, CLIPModel

    os.makedirs(folder, exist_ok=True)
    vocab = write_vocab(folder, learn_bpe(CORPUS, 200))
    sizes = dict(SIZES[size])
    projection_dim = sizes.pop("projection_dim")
    text = dict(
        vocab_size=len(vocab), max_position_embeddings=77, hidden_act=hidden_act, layer_norm_eps=1e-5,
        bos_token_id=vocab["<|startoftext|>"], eos_token_id=vocab["<|endoftext|>"], pad_token_id=vocab["<|endoftext|>"],
    )
    text.update(sizes)
    vision = dict(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2, image_size=32, patch_size=16)
    config = CLIPConfig(text_config=text, vision_config=vision, projection_dim=projection_dim)
    torch.manual_seed(seed)
    model = CLIPModel(config).float().eval()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if not (name.startswith("text_model.") or name == "text_projection.weight"):
                continue
            if name.endswith("layer_norm1.weight") or name.endswith("layer_norm2.weight") or name.endswith("final_layer_norm.weight"):
                p.copy_(1.0 + 0.3 * torch.randn_like(p))
            elif name.endswith(".bias"):
                p.copy_(0.2 * torch.randn_like(p))
            elif "embedding" in name:
                p.copy_(0.5 * torch.randn_like(p))
            else:
                p.copy_(torch.randn_like(p) / p.shape[-1] ** 0.5)
    model.save_pretrained(folder, safe_serialization=True)


def text_features(model, ids):
    out = model.get_text_features(input_ids=torch.tensor([ids]))
    return (out.pooler_output if hasattr(out, "pooler_output") else out)[0]


def reference(folder, prompts):
    """Token ids (transformers' tokenizer), float64 text features of each prompt, and the float32
    model's time for all prompts (one at a time, as `text embed` has no padding either)."""
    from transformers import CLIPModel, CLIPTokenizer

    tok = CLIPTokenizer.from_pretrained(folder)
    model = CLIPModel.from_pretrained(folder).eval()
    context = model.config.text_config.max_position_embeddings
    tokens = [tok(p, truncation=True, max_length=context)["input_ids"] for p in prompts]
    with torch.no_grad():
        start = time.perf_counter()
        for ids in tokens:
            text_features(model, ids)
        seconds = time.perf_counter() - start
        model = model.double()
        embeddings = [text_features(model, ids).tolist() for ids in tokens]
    return tokens, embeddings, seconds


def ours(binary, folder, prompts):
    cmd = [binary, "text", "embed", "--clip", folder, "--json"]
    for p in prompts:
        cmd += ["--text", p]
    start = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    seconds = time.perf_counter() - start
    rows = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert len(rows) == len(prompts), f"hoi-gpu printed {len(rows)} results for {len(prompts)} prompts"
    return rows, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hoi-gpu", default="target/release/hoi-gpu", help="path of the hoi-gpu binary")
    ap.add_argument("--clip", help="an existing CLIP folder (default: make a random tiny one)")
    ap.add_argument("--write-fixture", help="make the random model in this folder and write expected.json there")
    ap.add_argument("--size", choices=sorted(SIZES), default="tiny", help="text tower of the random model")
    ap.add_argument("--hidden-act", default="quick_gelu", help="MLP activation of the random model (quick_gelu, gelu, gelu_new)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tol", type=float, default=1e-4, help="max allowed relative error (to max |ref|)")
    args = ap.parse_args()
    torch.set_num_threads(2)

    tmp = tempfile.TemporaryDirectory()
    folder = args.clip or args.write_fixture or os.path.join(tmp.name, "clip_tiny")
    if not args.clip:
        make_random_clip(folder, args.seed, args.size, args.hidden_act)
    ref_tokens, ref_emb, torch_seconds = reference(folder, PROMPTS)
    if args.write_fixture:
        with open(os.path.join(folder, "expected.json"), "w", encoding="utf-8") as f:
            json.dump({
                "made_by": f"benches/peers/clip_text_parity.py --seed {args.seed}: transformers "
                           f"{__import__('transformers').__version__}, torch {torch.__version__}, float64",
                "prompts": PROMPTS, "tokens": ref_tokens, "embeddings": ref_emb,
            }, f, ensure_ascii=False, indent=1)
    rows, our_seconds = ours(args.hoi_gpu, folder, PROMPTS)

    failed, worst = False, 0.0
    for p, t, e, r in zip(PROMPTS, ref_tokens, ref_emb, rows):
        same = r["tokens"] == t
        scale = max(abs(v) for v in e)
        finite = all(math.isfinite(v) for v in r["embedding"])  # max() would silently skip NaN
        err = max(abs(a - b) for a, b in zip(r["embedding"], e)) / scale if finite else math.inf
        worst = max(worst, err)
        failed |= (not same) or err > args.tol or len(r["embedding"]) != len(e)
        print(f"{'ok ' if same else 'TOKENS DIFFER'} {len(t):3d} tokens  rel err {err:.2e}  {p[:50]!r}")
        if not same:
            print(f"    transformers {t}\n    hoi-gpu      {r['tokens']}")
    print(json.dumps({"prompts": len(PROMPTS), "tokens_equal": all(r["tokens"] == t for r, t in zip(rows, ref_tokens)),
                      "worst_rel_err": worst, "tol": args.tol,
                      # hoi-gpu: the whole process (adapter, weights, pipelines); torch: the forwards only
                      "hoi_gpu_process_s": round(our_seconds, 3), "torch_float32_forwards_s": round(torch_seconds, 3)}))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
