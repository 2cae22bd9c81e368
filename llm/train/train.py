"""Train roep's reasoning adapter: LoRA on SmolLM2-135M-Instruct, from the weights of the PyPI
package's GGUF, on the dialogues `roep dialogues` writes.

The model is rebuilt here in torch in the GGUF's own layout (llama.cpp's adjacent-pair rotary
embedding on its permuted query and key weights), from the dequantized Q4_1/Q8_0 tensors: the
weights the adapter is trained against are exactly the ones llama.cpp runs it with. Only the
adapter's matrices learn; the result is written as a GGUF LoRA adapter that llama.cpp applies at
load time (`general.type = adapter`, `lora_a` [in, r], `lora_b` [r, out] in ggml order).

usage: train.py --config llm/train/config.json --data DIALOGUES.jsonl --model MODEL.gguf --out DIR
       train.py --check --model MODEL.gguf     (the rebuilt model's greedy text against llama.cpp's)
"""
import argparse
import hashlib
import json
import math
import os
import random
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
import gguf

TARGETS = ["attn_q", "attn_k", "attn_v", "attn_output", "ffn_gate", "ffn_up", "ffn_down"]


def read_gguf(path):
    """Dequantized tensors (numpy, row-major as [out, in]) and the llama hyperparameters."""
    r = gguf.GGUFReader(path)

    def field(k):
        f = r.fields[k]
        return f.parts[f.data[0]].tolist()[0]

    cfg = {
        "n_layer": field("llama.block_count"),
        "n_embd": field("llama.embedding_length"),
        "n_head": field("llama.attention.head_count"),
        "n_head_kv": field("llama.attention.head_count_kv"),
        "n_ff": field("llama.feed_forward_length"),
        "rope_base": field("llama.rope.freq_base"),
        "eps": field("llama.attention.layer_norm_rms_epsilon"),
    }
    tensors = {}
    for t in r.tensors:
        a = gguf.quants.dequantize(t.data, t.tensor_type).astype(np.float32)
        tensors[t.name] = a.reshape([int(x) for x in reversed(t.shape.tolist())])
    return cfg, tensors


class Lora(torch.nn.Module):
    """y = x W^T + (alpha / r) (x A^T) B^T, W frozen."""

    def __init__(self, w, rank, alpha):
        super().__init__()
        self.register_buffer("w", torch.from_numpy(w))
        out_f, in_f = w.shape
        self.a = torch.nn.Parameter(torch.randn(rank, in_f) / math.sqrt(in_f))
        self.b = torch.nn.Parameter(torch.zeros(out_f, rank))
        self.scale = alpha / rank

    def forward(self, x):
        return x @ self.w.t() + self.scale * ((x @ self.a.t()) @ self.b.t())


def rms(x, w, eps):
    return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + eps) * w


def rope(x, cos, sin):
    """llama.cpp's normal mode: each adjacent pair (2i, 2i+1) rotated by angle pos * theta_i."""
    x0, x1 = x[..., 0::2], x[..., 1::2]
    out = torch.stack((x0 * cos - x1 * sin, x0 * sin + x1 * cos), dim=-1)
    return out.flatten(-2)


class Model(torch.nn.Module):
    def __init__(self, cfg, t, rank, alpha):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("embd", torch.from_numpy(t["token_embd.weight"]))
        self.register_buffer("out_norm", torch.from_numpy(t["output_norm.weight"]))
        self.layers = torch.nn.ModuleList()
        for i in range(cfg["n_layer"]):
            layer = torch.nn.Module()
            layer.register_buffer("attn_norm", torch.from_numpy(t[f"blk.{i}.attn_norm.weight"]))
            layer.register_buffer("ffn_norm", torch.from_numpy(t[f"blk.{i}.ffn_norm.weight"]))
            for name in TARGETS:
                setattr(layer, name, Lora(t[f"blk.{i}.{name}.weight"], rank, alpha))
            self.layers.append(layer)
        hd = cfg["n_embd"] // cfg["n_head"]
        self.hd = hd
        self.theta = cfg["rope_base"] ** (-torch.arange(0, hd, 2, dtype=torch.float32) / hd)

    def hidden(self, ids):
        c = self.cfg
        b, n = ids.shape
        x = self.embd[ids]
        pos = torch.arange(n, dtype=torch.float32)[:, None] * self.theta[None, :]
        cos, sin = pos.cos()[None, :, None, :], pos.sin()[None, :, None, :]
        rep = c["n_head"] // c["n_head_kv"]
        for L in self.layers:
            h = rms(x, L.attn_norm, c["eps"])
            q = rope(L.attn_q(h).view(b, n, c["n_head"], self.hd), cos, sin)
            k = rope(L.attn_k(h).view(b, n, c["n_head_kv"], self.hd), cos, sin)
            v = L.attn_v(h).view(b, n, c["n_head_kv"], self.hd)
            k, v = k.repeat_interleave(rep, dim=2), v.repeat_interleave(rep, dim=2)
            a = F.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2), is_causal=True)
            x = x + L.attn_output(a.transpose(1, 2).reshape(b, n, c["n_embd"]))
            h = rms(x, L.ffn_norm, c["eps"])
            x = x + L.ffn_down(F.silu(L.ffn_gate(h)) * L.ffn_up(h))
        return rms(x, self.out_norm, c["eps"])

    def logits(self, hidden):
        return hidden @ self.embd.t()

    def adapter(self):
        for i, L in enumerate(self.layers):
            for name in TARGETS:
                m = getattr(L, name)
                yield f"blk.{i}.{name}.weight", m.a.detach().numpy(), m.b.detach().numpy()


def load_adapter(model, path):
    """Puts an adapter GGUF's matrices into the model's LoRA layers (for --check)."""
    r = gguf.GGUFReader(path)
    alpha = r.fields["adapter.lora.alpha"]
    alpha = alpha.parts[alpha.data[0]].tolist()[0]
    t = {x.name: gguf.quants.dequantize(x.data, x.tensor_type).astype(np.float32).reshape([int(d) for d in reversed(x.shape.tolist())]) for x in r.tensors}
    for i, L in enumerate(model.layers):
        for name in TARGETS:
            a, b = t[f"blk.{i}.{name}.weight.lora_a"], t[f"blk.{i}.{name}.weight.lora_b"]
            m = getattr(L, name)
            m.a = torch.nn.Parameter(torch.from_numpy(a))
            m.b = torch.nn.Parameter(torch.from_numpy(b))
            m.scale = alpha / a.shape[0]


def greedy(model, ids, n):
    ids = list(ids)
    with torch.no_grad():
        for _ in range(n):
            h = model.hidden(torch.tensor([ids]))
            ids.append(int(model.logits(h[0, -1]).argmax()))
    return ids


def load_data(path, size_copies):
    """(ids, train mask) per dialogue; the structured chain's size questions `size_copies` times."""
    rows = []
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            for _ in range(size_copies if r["source"] == "size" else 1):
                rows.append((r["ids"], r["train"]))
    return rows


def cpu_has(flag):
    """Whether /proc/cpuinfo lists `flag` (False where there is no /proc)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(flag in line.split() for line in f if line.startswith("flags"))
    except OSError:
        return False


def batches(rows, max_tokens, rng):
    """Length-sorted buckets of at most `max_tokens` padded tokens, shuffled."""
    order = sorted(range(len(rows)), key=lambda i: len(rows[i][0]))
    out, cur = [], []
    for i in order:
        longest = max([len(rows[j][0]) for j in cur] + [len(rows[i][0])])
        if cur and longest * (len(cur) + 1) > max_tokens:
            out.append(cur)
            cur = []
        cur.append(i)
    if cur:
        out.append(cur)
    rng.shuffle(out)
    return out


def step_loss(model, rows, idx, pad, decision_weight=1.0):
    """Mean cross-entropy over the learnt tokens (mask 1 or 2), and their count. With a
    `decision_weight` other than 1 the tokens marked 2 (a reply's decision, `roep dialogues
    --mark-decisions`) weigh that much and the mean is weighted; validation always uses 1."""
    n = max(len(rows[i][0]) for i in idx)
    ids = torch.full((len(idx), n), pad, dtype=torch.long)
    mask = torch.zeros((len(idx), n), dtype=torch.uint8)
    for k, i in enumerate(idx):
        t, m = rows[i]
        ids[k, : len(t)] = torch.tensor(t)
        mask[k, : len(m)] = torch.tensor(m, dtype=torch.uint8)
    h = model.hidden(ids)
    # Position p predicts token p + 1: the logits are computed only where that token is learnt.
    sel = mask[:, 1:] > 0
    logits = model.logits(h[:, :-1][sel])
    if decision_weight == 1.0:
        return F.cross_entropy(logits, ids[:, 1:][sel]), int(sel.sum())
    ce = F.cross_entropy(logits.float(), ids[:, 1:][sel], reduction="none")
    w = torch.where(mask[:, 1:][sel] == 2, float(decision_weight), 1.0)
    return (ce * w).sum() / w.sum(), int(sel.sum())


def write_adapter(model, path, alpha, meta):
    w = gguf.GGUFWriter(path, "llama")
    w.add_string("general.type", "adapter")
    w.add_string("adapter.type", "lora")
    w.add_float32("adapter.lora.alpha", float(alpha))
    for k, v in meta.items():
        w.add_string(f"roep.{k}", str(v))
    for name, a, b in model.adapter():
        w.add_tensor(f"{name}.lora_a", a.astype(np.float16))
        w.add_tensor(f"{name}.lora_b", b.astype(np.float16))
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()


def loss_svg(rows, path):
    """The training loss per logged step, and the validation losses, as a small SVG."""
    pts = [(r["step"], r["loss"]) for r in rows if r["loss"] is not None]
    val = [(r["step"], r["val_loss"]) for r in rows if r.get("val_loss") is not None]
    if not pts:
        return
    w, h, m = 640, 360, 50
    xmax = max(p[0] for p in pts) or 1
    ymax = max(max(p[1] for p in pts), max([v[1] for v in val] or [0])) * 1.05
    sx = lambda x: m + (w - 2 * m) * x / xmax
    sy = lambda y: h - m - (h - 2 * m) * y / ymax
    line = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in pts)
    vline = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in val)
    ticks = "".join(f'<text x="{m - 8}" y="{sy(ymax * k / 4):.1f}" text-anchor="end" font-size="11">{ymax * k / 4:.2f}</text>' for k in range(5))
    svg = f'''<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif">
<rect width="{w}" height="{h}" fill="white"/>
<text x="{w / 2}" y="20" text-anchor="middle" font-size="14">roep adapter: cross-entropy of the reply tokens</text>
<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="black"/><line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="black"/>
{ticks}<text x="{w / 2}" y="{h - 12}" text-anchor="middle" font-size="12">optimizer step (of {xmax})</text>
<polyline fill="none" stroke="#1f77b4" stroke-width="1.5" points="{line}"/>
<polyline fill="none" stroke="#d62728" stroke-width="2" points="{vline}"/>
<text x="{w - m}" y="{m}" text-anchor="end" font-size="12" fill="#1f77b4">training</text>
<text x="{w - m}" y="{m + 16}" text-anchor="end" font-size="12" fill="#d62728">held-out dialogues</text>
</svg>'''
    with open(path, "w") as f:
        f.write(svg)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--config")
    ap.add_argument("--data")
    ap.add_argument("--out")
    ap.add_argument("--check", action="store_true", help="greedy text of the rebuilt base model, to compare with llama.cpp's")
    ap.add_argument("--adapter", help="with --check: apply this adapter GGUF first")
    args = ap.parse_args()
    cfg, tensors = read_gguf(args.model)
    if args.check:
        torch.set_num_threads(2)
        model = Model(cfg, tensors, 1, 1.0)
        if args.adapter:
            load_adapter(model, args.adapter)
        # "<|im_start|>system\nYou are a helpful AI assistant named SmolLM, trained by Hugging Face<|im_end|>\n<|im_start|>user\nName a fruit.<|im_end|>\n<|im_start|>assistant\n"
        prompt = [int(x) for x in os.environ["ROEP_CHECK_IDS"].split(",")]
        print(",".join(str(t) for t in greedy(model, prompt, 12)[len(prompt):]))
        return
    conf = json.load(open(args.config))
    for k in ["seed", "rank", "alpha", "lr", "epochs", "batch_tokens", "warmup_steps", "threads", "val_fraction", "bf16", "size_copies"]:
        if k not in conf:
            sys.exit(f"{args.config}: the key `{k}` is missing")
    if conf["bf16"] and not cpu_has("avx512f"):
        # Measured: on a 2-core AMD EPYC with AVX2 only, torch 2.15's bf16 autocast ran 6 steps
        # in 77 minutes, about 60 times slower than on the AVX-512 machine that trained the
        # shipped adapter (315 steps in 65 minutes).
        print(
            "warning: this CPU has no AVX-512, so torch runs bf16 matrix products in a slow fallback; "
            "training will take many hours, not about an hour (llm/train/README.md)",
            file=sys.stderr,
            flush=True,
        )
    torch.manual_seed(conf["seed"])
    rng = random.Random(conf["seed"])
    torch.set_num_threads(conf["threads"])
    rows = load_data(args.data, conf.get("size_copies", 1))
    rng.shuffle(rows)
    n_val = max(1, int(len(rows) * conf["val_fraction"]))
    val, train = rows[:n_val], rows[n_val:]
    model = Model(cfg, tensors, conf["rank"], conf["alpha"])
    del tensors
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=conf["lr"], weight_decay=0.0)
    plan = [batches(train, conf["batch_tokens"], rng) for _ in range(conf["epochs"])]
    total = sum(len(p) for p in plan)
    sched = lambda s: min(1.0, (s + 1) / conf["warmup_steps"]) * 0.5 * (1 + math.cos(math.pi * min(s, total) / total))
    os.makedirs(args.out, exist_ok=True)
    log_rows, step, t0, seen = [], 0, time.time(), 0
    pad = 2
    val_batches = batches(val, conf["batch_tokens"], random.Random(0))

    def validate():
        with torch.no_grad():
            tot, n = 0.0, 0
            for idx in val_batches:
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=conf.get("bf16", False)):
                    loss, k = step_loss(model, val, idx, pad)
                tot += float(loss) * k
                n += k
        return tot / max(n, 1)

    with open(os.path.join(args.out, "train_log.csv"), "w") as log:
        log.write("step,epoch,tokens,loss,val_loss,lr,seconds\n")
        for epoch, ep in enumerate(plan):
            for idx in ep:
                for g in opt.param_groups:
                    g["lr"] = conf["lr"] * sched(step)
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=conf.get("bf16", False)):
                    loss, k = step_loss(model, train, idx, pad, conf.get("decision_weight", 1.0))
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
                seen += sum(len(train[i][0]) for i in idx)
                step += 1
                row = {"step": step, "epoch": epoch, "tokens": seen, "loss": float(loss.detach()), "val_loss": None, "lr": opt.param_groups[0]["lr"], "seconds": time.time() - t0}
                if step % conf.get("val_every", 200) == 0 or step == total:
                    row["val_loss"] = validate()
                log_rows.append(row)
                if step % 10 == 0 or row["val_loss"] is not None:
                    val_text = "" if row["val_loss"] is None else f"{row['val_loss']:.5f}"
                    log.write(f"{step},{epoch},{seen},{row['loss']:.5f},{val_text},{row['lr']:.6g},{row['seconds']:.1f}\n")
                    log.flush()
                    print(f"step {step}/{total} epoch {epoch} loss {row['loss']:.4f} val {row['val_loss']} {seen / (time.time() - t0):.0f} tok/s", flush=True)
    meta = {"base_sha256": sha256(args.model), "data_sha256": sha256(args.data), "steps": step, "train_seconds": round(time.time() - t0, 1)}
    write_adapter(model, os.path.join(args.out, "adapter.gguf"), conf["alpha"], meta)
    loss_svg(log_rows, os.path.join(args.out, "loss.svg"))
    with open(os.path.join(args.out, "metrics.json"), "w") as f:
        json.dump({**meta, "final_val_loss": log_rows[-1]["val_loss"], "dialogues": len(train), "val_dialogues": len(val), "config": conf}, f, indent=2)
    print(f"wrote {args.out} in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
