"""Train roep's detector on `roep dataset` renders and export it to ONNX.

    python vision/train/train.py --config vision/train/config.json --out vision/models/roep-det

reads the datasets the config names (each a `roep dataset --out DIR`), trains, and writes
model.onnx, config.json (classes, input, what the outputs mean), metrics.json,
train_log.csv and SHA256SUMS into --out. vision/train/README.md has the whole recipe.
"""
import argparse
import hashlib
import json
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from model import STRIDE, Detector, Exported  # noqa: E402

SIZE = 256
CELLS = SIZE // STRIDE


def load_set(directory, categories=None):
    """Images as one uint8 array [N,H,W,3] (decoded once, cached beside the set) and each
    image's objects as rows (class, x0, y0, x1, y1, visible_fraction)."""
    with open(os.path.join(directory, "annotations.json")) as f:
        doc = json.load(f)
    cats = [c["name"] for c in sorted(doc["categories"], key=lambda c: c["id"])]
    if categories is not None and cats != categories:
        raise SystemExit(f"{directory}: its categories differ from the first set's")
    images = sorted(doc["images"], key=lambda i: i["id"])
    for im in images:
        if (im["width"], im["height"]) != (SIZE, SIZE):
            raise SystemExit(f"{directory}: image {im['file_name']} is {im['width']}x{im['height']}, expected {SIZE}x{SIZE}")
    cache = os.path.join(directory, "images.u8.npy")
    if os.path.exists(cache) and os.path.getmtime(cache) >= os.path.getmtime(os.path.join(directory, "annotations.json")):
        pixels = np.load(cache, mmap_mode="r")
    else:
        pixels = np.empty((len(images), SIZE, SIZE, 3), np.uint8)
        for k, im in enumerate(images):
            pixels[k] = np.asarray(Image.open(os.path.join(directory, im["file_name"])).convert("RGB"))
            if k % 2000 == 0:
                print(f"  decoding {directory}: {k}/{len(images)}", flush=True)
        np.save(cache, pixels)
    row = {im["id"]: k for k, im in enumerate(images)}
    objects = [[] for _ in images]
    for a in doc["annotations"]:
        x, y, w, h = a["bbox"]
        objects[row[a["image_id"]]].append((a["category_id"] - 1, x, y, x + w, y + h, a["visible_fraction"]))
    return cats, pixels, [np.array(o, np.float32).reshape(-1, 6) for o in objects]


def radius(w, h, min_overlap=0.7):
    """CenterNet's Gaussian radius (in cells) for a box of w x h cells."""
    a1, b1, c1 = 1, h + w, w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(b1 * b1 - 4 * a1 * c1)) / 2
    a2, b2, c2 = 4, 2 * (h + w), (1 - min_overlap) * w * h
    r2 = (b2 + math.sqrt(b2 * b2 - 4 * a2 * c2)) / 2
    a3, b3, c3 = 4 * min_overlap, -2 * min_overlap * (h + w), (min_overlap - 1) * w * h
    r3 = (b3 + math.sqrt(b3 * b3 - 4 * a3 * c3)) / 2
    return max(0.0, min(r1, r2, r3))


def targets(objects, classes, flips, cfg):
    """Heatmap, ignore weights and the regression targets of a batch."""
    b = len(objects)
    heat = np.zeros((b, classes, CELLS, CELLS), np.float32)
    weight = np.ones((b, classes, CELLS, CELLS), np.float32)
    idx, size, off = [], [], []
    ys, xs = np.mgrid[0:CELLS, 0:CELLS]
    for i, (rows, flip) in enumerate(zip(objects, flips)):
        for cls, x0, y0, x1, y1, vf in rows:
            cls = int(cls)
            if flip:
                x0, x1 = SIZE - x1, SIZE - x0
            if vf < cfg["positive_visible_fraction"]:
                # Too hidden to demand, too present to punish: no loss inside its box.
                cx0, cy0 = int(x0 // STRIDE), int(y0 // STRIDE)
                cx1, cy1 = int(math.ceil(x1 / STRIDE)), int(math.ceil(y1 / STRIDE))
                weight[i, cls, cy0:cy1, cx0:cx1] = 0.0
                continue
            cx, cy = (x0 + x1) / 2 / STRIDE, (y0 + y1) / 2 / STRIDE
            ix, iy = min(int(cx), CELLS - 1), min(int(cy), CELLS - 1)
            r = radius((x1 - x0) / STRIDE, (y1 - y0) / STRIDE)
            sigma = max(r, 0.0) / 3 + 1e-3 if r > 0 else 0.35
            g = np.exp(-((xs - ix) ** 2 + (ys - iy) ** 2) / (2 * sigma * sigma))
            np.maximum(heat[i, cls], g, out=heat[i, cls])
            heat[i, cls, iy, ix] = 1.0
            idx.append((i, iy, ix))
            size.append((math.log(max(x1 - x0, 1.0)), math.log(max(y1 - y0, 1.0))))
            off.append((cx - ix, cy - iy))
    return heat, weight, np.array(idx, np.int64).reshape(-1, 3), np.array(size, np.float32).reshape(-1, 2), np.array(off, np.float32).reshape(-1, 2)


LOG_FLOOR = math.log(1e-4)


def focal_terms(x, heat, weight):
    """CenterNet's penalty-reduced focal loss on the logits x (p = sigmoid(x)), summed over the
    maps and divided by the number of peaks, and its gradient in closed form:

        peaks:  loss -(1 - p)^2 log p,              gradient -(1 - p)^2 [(1 - p) [log p > floor] - 2 p log p]
        others: loss -p^2 (1 - heat)^4 w log(1 - p), gradient -p^2 (1 - heat)^4 w [2 (1 - p) log(1 - p) - p [log(1 - p) > floor]]

    with both logs floored at log 1e-4 (where the floor holds, its log has no gradient)."""
    pos = heat.eq(1)
    n = pos.sum().clamp(min=1).to(x.dtype)
    p = torch.sigmoid(x)
    q = 1 - p
    wn = ((1 - heat) ** 4 * weight).masked_fill(pos, 0.0)
    log_p = F.logsigmoid(x)
    log_q = log_p - x  # log(1 - p)
    live_p, live_q = log_p > LOG_FLOOR, log_q > LOG_FLOOR
    log_p, log_q = log_p.clamp(min=LOG_FLOOR), log_q.clamp(min=LOG_FLOOR)
    qq, pp = q * q, p * p
    loss = -(torch.where(pos, log_p * qq, 0.0).sum() + (log_q * pp * wn).sum()) / n
    grad = -torch.where(pos, qq * (q * live_p - 2 * p * log_p), pp * wn * (2 * q * log_q - p * live_q)) / n
    return loss, grad


# torch.compile fuses the twenty-odd passes over the 32 x 27 x 64 x 64 maps into one loop: the
# loss with autograd ops and its backward were about 130 of the step's 355 ms, this is 13 ms
# (session 7 profile). The first call compiles (about 20 s, needs a C++ compiler).
_focal_terms = None


class FocalLoss(torch.autograd.Function):
    @staticmethod
    def forward(ctx, logits, heat, weight, compiled):
        global _focal_terms
        fn = focal_terms
        if compiled:
            if _focal_terms is None:
                _focal_terms = torch.compile(focal_terms, dynamic=False)
            fn = _focal_terms
        loss, grad = fn(logits.detach(), heat, weight)
        ctx.save_for_backward(grad)
        return loss

    @staticmethod
    def backward(ctx, g):
        (grad,) = ctx.saved_tensors
        return grad * g, None, None, None


def focal(logits, heat, weight, compiled=False):
    """The focal loss of `focal_terms`, differentiable in `logits`; `compiled` runs it through
    torch.compile."""
    return FocalLoss.apply(logits, heat, weight, compiled)


def focal_reference(logits, heat, weight):
    """The same loss through autograd ops (`--check-loss` compares FocalLoss with it)."""
    p = torch.sigmoid(logits)
    pos = heat.eq(1)
    log_p = F.logsigmoid(logits).clamp(min=LOG_FLOOR)
    log_not_p = F.logsigmoid(-logits).clamp(min=LOG_FLOOR)
    pos_loss = (log_p * (1 - p) ** 2)[pos].sum()
    neg_loss = (log_not_p * p ** 2 * ((1 - heat) ** 4 * weight).masked_fill(pos, 0.0)).sum()
    return -(pos_loss + neg_loss) / pos.sum().clamp(min=1)


def giou_loss(pred, target):
    """Mean 1 - GIoU of boxes given as (x0, y0, x1, y1) rows. Unlike L1 on offsets, it weighs a
    pixel's error against the box's own size, which is what IoU 0.5 judges a 2-pixel key by."""
    lt = torch.maximum(pred[:, :2], target[:, :2])
    rb = torch.minimum(pred[:, 2:], target[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(1)
    area = lambda b: (b[:, 2:] - b[:, :2]).clamp(min=0).prod(1)
    union = area(pred) + area(target) - inter
    hull = (torch.maximum(pred[:, 2:], target[:, 2:]) - torch.minimum(pred[:, :2], target[:, :2])).prod(1)
    giou = inter / union.clamp(min=1e-6) - (hull - union) / hull.clamp(min=1e-6)
    return (1 - giou).mean()


def boxes_at(yy, xx, log_size, offset):
    """(x0, y0, x1, y1) in pixels from cells and the size/offset heads' values there."""
    cx = (xx.float() + offset[:, 0]) * STRIDE
    cy = (yy.float() + offset[:, 1]) * STRIDE
    w, h = torch.exp(log_size[:, 0]), torch.exp(log_size[:, 1])
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)


def batch_tensors(picks, flips):
    """One normalised batch from (pixels, row) picks, flipped rows mirrored, folded 4x4 into
    [B,48,64,64] with the channel order of `pixel_unshuffle` and channels-last memory (what the
    network's first convolution reads, see `Detector.folded`)."""
    raw = np.empty((len(picks), SIZE, SIZE, 3), np.uint8)
    for j, (pixels, k) in enumerate(picks):
        raw[j] = pixels[k][:, ::-1] if flips[j] else pixels[k]
    # (b, y, i, x, j, c) -> (b, y, x, c, i, j): pixel (c, 4y+i, 4x+j) lands in channel 16c+4i+j.
    folded = raw.reshape(len(picks), CELLS, STRIDE, CELLS, STRIDE, 3).transpose(0, 1, 3, 5, 2, 4)
    folded = np.ascontiguousarray(folded).reshape(len(picks), CELLS, CELLS, 3 * STRIDE * STRIDE)
    x = torch.from_numpy(folded).permute(0, 3, 1, 2).float()
    return x.sub_(127.5).div_(63.75)


def decode(peaks, size, offset, threshold, top=40):
    """Boxes of one image from the exported outputs: (class, score, x0, y0, x1, y1)."""
    c, h, w = peaks.shape
    flat = peaks.reshape(-1)
    order = np.argsort(-flat)[:top]
    out = []
    for k in order:
        s = float(flat[k])
        if s < threshold:
            break
        cls, rem = divmod(int(k), h * w)
        iy, ix = divmod(rem, w)
        cx = (ix + offset[0, iy, ix]) * STRIDE
        cy = (iy + offset[1, iy, ix]) * STRIDE
        bw, bh = size[0, iy, ix], size[1, iy, ix]
        out.append((cls, s, cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2))
    return out


def iou(a, b):
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def onnx_detections(onnx_path, pixels, threads, floor):
    """Each image's decoded detections down to score `floor`, through ONNX Runtime as roep runs
    the model."""
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    session = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    out = []
    for k in range(len(pixels)):
        x = np.ascontiguousarray(pixels[k].transpose(2, 0, 1)[None]).astype(np.float32)
        peaks, size, offset, _ = session.run(None, {"image": x})
        out.append(decode(peaks[0], size[0], offset[0], floor, top=60))
    return out


def judge(detection, truth):
    """True when the detection overlaps an object of its class at IoU 0.5, False when it
    overlaps none, None when its object is less than half visible (neither right nor wrong,
    as in `roep detect-eval`)."""
    cls, _, *box = detection
    match = [t for t in truth if int(t[0]) == cls and iou(box, t[1:5]) >= 0.5]
    if match and match[0][5] < 0.5:
        return None
    return bool(match)


def counts(decoded, val, classes, grid):
    """Right and wrong detections per class at each threshold of `grid`, and the objects at least
    half visible per class, over the validation sets."""
    tp = np.zeros((classes, len(grid)))
    fp = np.zeros((classes, len(grid)))
    gt = np.zeros(classes)
    for dets_of_set, (_, ob) in zip(decoded, val):
        for dets, truth in zip(dets_of_set, ob):
            for t in truth:
                if t[5] >= 0.5:
                    gt[int(t[0])] += 1
            for d in dets:
                right = judge(d, truth)
                if right is None:
                    continue
                for g, th in enumerate(grid):
                    if d[1] >= th:
                        (tp if right else fp)[d[0], g] += 1
    return tp, fp, gt


def calibrate_categories(decoded, val, supercats, grid, floors):
    """Per-class thresholds on `grid` that hold each size category's precision, not each
    class's, at its floor (`floors`, e.g. {"Small": 0.955}): the targets are per category, and a
    per-class floor spends recall where a class has few validation detections (session 7: coin
    was held at 0.85 for 14% recall). Greedy, per category: every class starts at the top of
    the grid; the lowering (any class, to any lower grid value) with the most right detections
    per wrong one is taken while the category stays at its floor and the lowering adds more
    right than wrong detections. A category without a floor keeps the top of the grid."""
    classes = len(supercats)
    tp, fp, _ = counts(decoded, val, classes, grid)
    top = len(grid) - 1
    pick = [top] * classes
    for cat, floor in floors.items():
        members = [c for c in range(classes) if supercats[c] == cat]
        while True:
            right = sum(tp[c, pick[c]] for c in members)
            wrong = sum(fp[c, pick[c]] for c in members)
            best = None
            for c in members:
                for g in range(pick[c]):
                    dt, dw = tp[c, g] - tp[c, pick[c]], fp[c, g] - fp[c, pick[c]]
                    if dt <= dw or (right + dt) / max(right + dt + wrong + dw, 1) < floor:
                        continue
                    key = (dt / max(dw, 0.5), -g)
                    if best is None or key > best[0]:
                        best = (key, c, g)
            if best is None:
                break
            pick[best[1]] = best[2]
    return [float(grid[g]) for g in pick]


def finish(out, cfg, val, cats, supercats, metrics, threads):
    """Thresholds, validation metrics, config, checksums for an exported model.onnx in `out`."""
    onnx_path = os.path.join(out, "model.onnx")
    if os.path.exists(os.path.join(out, "train_log.csv")):
        plot_log(os.path.join(out, "train_log.csv"), os.path.join(out, "loss.svg"))
    grid = [round(0.25 + 0.05 * k, 2) for k in range(cfg.get("threshold_steps", 11))]
    # Every threshold is at least the grid's lowest, so one pass at that floor serves both.
    decoded = [onnx_detections(onnx_path, px, threads, min(grid)) for px, _ in val]
    thresholds = calibrate_categories(decoded, val, supercats, grid, cfg["category_precision"])
    print("per-class thresholds:", dict(zip(cats, thresholds)), flush=True)
    for name, dets, (_, ob) in zip(cfg["val"], decoded, val):
        metrics[f"val:{name}"] = evaluate(dets, ob, supercats, thresholds)
        print(name, json.dumps(metrics[f"val:{name}"]), flush=True)
    classes = len(cats)
    model_cfg = {
        "format": "roep-centernet-1",
        "classes": cats,
        "supercategories": supercats,
        "input": {"name": "image", "shape": [1, 3, SIZE, SIZE], "layout": "NCHW RGB, 0..255 as float32; normalisation is inside the graph"},
        "outputs": {
            "peaks": f"[1,{classes},{CELLS},{CELLS}] per-class centre scores in 0..1, zero where not a 3x3 local maximum",
            "size": f"[1,2,{CELLS},{CELLS}] box width and height in pixels",
            "offset": f"[1,2,{CELLS},{CELLS}] centre offset within the cell, in cells (x, y)",
            "features": f"[1,{classes},4,4] per-class centre scores in 0..1 before peak suppression, max-pooled to 4x4 (the RL agent's pixels observation)",
        },
        "stride": STRIDE,
        "score_threshold": cfg["score_threshold"],
        "class_thresholds": dict(zip(cats, thresholds)),
        "training": cfg,
    }
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(model_cfg, f, indent=2)
    with open(os.path.join(out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=2)
    with open(os.path.join(out, "SHA256SUMS"), "w") as f:
        for name in ("model.onnx", "config.json"):
            f.write(f"{sha256(os.path.join(out, name))}  {name}\n")


def evaluate(decoded, objects, supercats, thresholds):
    """Recall (objects at least half visible) and precision per size category at IoU 0.5 with
    the per-class thresholds."""
    keys = ("Large", "Medium", "Small")
    tp, gt, fp, det = ({k: 0 for k in keys} for _ in range(4))
    for dets, truth in zip(decoded, objects):
        dets = [d for d in dets if d[1] >= thresholds[d[0]]]
        for d in dets:
            right = judge(d, truth)
            if right is None:
                continue
            det[supercats[d[0]]] += 1
            fp[supercats[d[0]]] += not right
        for t in truth:
            if t[5] < 0.5:
                continue
            sc = supercats[int(t[0])]
            gt[sc] += 1
            tp[sc] += any(d[0] == int(t[0]) and iou(d[2:], t[1:5]) >= 0.5 for d in dets)
    return {k: {"recall": tp[k] / max(gt[k], 1), "precision": 1 - fp[k] / max(det[k], 1), "objects": gt[k], "detections": det[k]} for k in keys}


def plot_log(csv_path, svg_path):
    """The training losses against steps as a small SVG (no plotting library needed)."""
    import csv
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if len(rows) < 2:
        return
    series = [("loss", "#222"), ("heat", "#d62728"), ("size", "#1f77b4"), ("offset", "#2ca02c"), ("giou", "#9467bd")]
    series = [(k, c) for k, c in series if k in rows[0]]
    w, h, m = 640, 360, 48
    xmax = float(rows[-1]["step"])
    ymax = max(float(r["loss"]) for r in rows[len(rows) // 20:]) * 1.1
    sx = lambda v: m + (w - 2 * m) * v / xmax
    sy = lambda v: h - m - (h - 2 * m) * min(v, ymax) / ymax
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="#888"/><line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="#888"/>',
           f'<text x="{w / 2}" y="{h - 12}" text-anchor="middle">training step (batch of 32)</text>',
           f'<text x="{m}" y="{m - 14}">roep detector training loss (clipped at {ymax:.2f})</text>']
    for k in range(5):
        v = ymax * k / 4
        out.append(f'<text x="{m - 6}" y="{sy(v) + 4:.1f}" text-anchor="end">{v:.2f}</text>')
        x = xmax * k / 4
        out.append(f'<text x="{sx(x):.1f}" y="{h - m + 16}" text-anchor="middle">{int(x)}</text>')
    for i, (key, colour) in enumerate(series):
        pts = " ".join(f"{sx(float(r['step'])):.1f},{sy(float(r[key])):.1f}" for r in rows)
        out.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" points="{pts}"/>')
        out.append(f'<text x="{w - m - 60}" y="{m + 16 * i}" fill="{colour}">{key}</text>')
    out.append("</svg>")
    with open(svg_path, "w") as f:
        f.write("\n".join(out))


def export(net, onnx_path):
    """The ONNX graph roep runs: see model.Exported."""
    exported = Exported(net).eval()
    torch.onnx.export(exported, torch.zeros(1, 3, SIZE, SIZE), onnx_path, input_names=["image"],
                      output_names=["peaks", "size", "offset", "features"], opset_version=17, dynamo=False)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_loss():
    """FocalLoss against `focal_reference` on logits big enough to reach the log floor."""
    torch.manual_seed(0)
    x = torch.randn(4, 27, 16, 16, dtype=torch.float64) * 6
    heat = torch.rand(x.shape, dtype=torch.float64) ** 3
    heat[heat > 0.9] = 1.0
    weight = (torch.rand(x.shape, dtype=torch.float64) > 0.1).double()
    ref_x = x.clone().requires_grad_()
    ref = focal_reference(ref_x, heat, weight)
    ref.backward()
    for compiled in (False, True):
        fx = x.clone().requires_grad_()
        loss = focal(fx, heat, weight, compiled)
        loss.backward()
        dl, dg = abs(loss.item() - ref.item()), (fx.grad - ref_x.grad).abs().max().item()
        print(f"{'compiled' if compiled else 'eager'}: loss {loss.item():.6f} (autograd {ref.item():.6f}), max gradient difference {dg:.2e}")
        if dl > 1e-9 * abs(ref.item()) or dg > 1e-12:
            raise SystemExit("the fused focal loss disagrees with autograd")
    print("focal loss: ok")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", help="training config (JSON): datasets, epochs, batch, lr, seed")
    ap.add_argument("--out", help="where model.onnx, config.json, metrics.json go")
    ap.add_argument("--data-root", default=None, help="directory the config's dataset paths are relative to (default: its own)")
    ap.add_argument("--smoke", action="store_true", help="a few steps on a few images, to check the pipeline")
    ap.add_argument("--export-only", action="store_true",
                    help="no training: export --out/weights.pt (saved by a training run) to model.onnx again, then calibrate as --calibrate-only")
    ap.add_argument("--check-loss", action="store_true",
                    help="no training: check the fused focal loss and its closed-form gradient (eager and compiled) against autograd, then exit")
    ap.add_argument("--calibrate-only", action="store_true",
                    help="no training: choose thresholds and rewrite config.json, metrics.json and SHA256SUMS for the model.onnx already in --out")
    args = ap.parse_args()
    if args.check_loss:
        check_loss()
        return
    if not args.config or not args.out:
        ap.error("--config and --out are required (except with --check-loss)")
    with open(args.config) as f:
        cfg = json.load(f)
    floors = cfg.get("category_precision")
    if not isinstance(floors, dict) or not floors:
        # Checked before training: calibration, which needs it, runs only at the end.
        raise SystemExit(f"{args.config}: needs \"category_precision\", the validation precision floor per size category, e.g. {{\"Large\": 0.97, \"Medium\": 0.97, \"Small\": 0.948}}")
    root = args.data_root or os.path.dirname(os.path.abspath(args.config))
    torch.manual_seed(cfg["seed"])
    rng = np.random.default_rng(cfg["seed"])
    torch.set_num_threads(cfg.get("threads", 2))

    if args.export_only:
        net = Detector(len(load_set(os.path.join(root, cfg["val"][0]))[0]), cfg["width"], cfg.get("head_conv", False))
        net.load_state_dict(torch.load(os.path.join(args.out, "weights.pt")))
        export(net.eval(), os.path.join(args.out, "model.onnx"))
        args.calibrate_only = True
    if args.calibrate_only:
        val = []
        cats = None
        for d in cfg["val"]:
            cats, px, ob = load_set(os.path.join(root, d), cats)
            val.append((px, ob))
        with open(os.path.join(root, cfg["val"][0], "annotations.json")) as f:
            supercats = [c["supercategory"] for c in sorted(json.load(f)["categories"], key=lambda c: c["id"])]
        with open(os.path.join(args.out, "metrics.json")) as f:
            old = json.load(f)
        metrics = {k: old[k] for k in ("train_seconds", "steps", "images_seen") if k in old}
        metrics["note"] = "the validation sets also chose the per-class thresholds; roep detect-eval on unseen seeds is the real test"
        finish(args.out, cfg, val, cats, supercats, metrics, cfg.get("threads", 2))
        return
    cats, sets = None, []
    for d in cfg["train"]:
        cats, px, ob = load_set(os.path.join(root, d), cats)
        sets.append((px, ob))
    val = [load_set(os.path.join(root, d), cats)[1:] for d in cfg["val"]]
    with open(os.path.join(root, cfg["train"][0], "annotations.json")) as f:
        supercats = [c["supercategory"] for c in sorted(json.load(f)["categories"], key=lambda c: c["id"])]
    index = [(s, k) for s, (px, _) in enumerate(sets) for k in range(len(px))]
    if args.smoke:
        index = index[:64]
    classes = len(cats)
    net = Detector(classes, cfg["width"], cfg.get("head_conv", False)).to(memory_format=torch.channels_last)
    epochs, bs = cfg["epochs"] if not args.smoke else 1, cfg["batch"]
    steps = epochs * (len(index) // bs)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"])
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg["lr"], total_steps=steps, pct_start=0.05)
    os.makedirs(args.out, exist_ok=True)
    log = open(os.path.join(args.out, "train_log.csv"), "w")
    log.write("step,epoch,lr,loss,heat,size,offset,giou,images_per_s\n")
    t0, step = time.time(), 0

    def batches():
        """(epoch, input batch, targets) in training order; the only user of `rng`."""
        for epoch in range(epochs):
            order = rng.permutation(len(index))
            for s in range(0, len(order) - bs + 1, bs):
                pick = [index[i] for i in order[s:s + bs]]
                flips = rng.random(bs) < 0.5
                x = batch_tensors([(sets[si][0], k) for si, k in pick], flips)
                yield epoch, x, targets([sets[si][1][k] for si, k in pick], classes, flips, cfg)

    net.train()
    # Batches are made in this thread: a prefetching thread beside PyTorch's two threads on two
    # cores cut the step rate from about 90 to 66 images/s (session 6).
    for epoch, x, (heat, weight, idx, size_t, off_t) in batches():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.get("bf16", True)):
            h, sz, of, _ = net.folded(x)
        h, sz, of = h.float(), sz.float(), of.float()
        lh = focal(h, torch.from_numpy(heat), torch.from_numpy(weight), cfg.get("compile_loss", False))
        if len(idx):
            i, yy, xx = torch.from_numpy(idx).T
            size_t, off_t = torch.from_numpy(size_t), torch.from_numpy(off_t)
            ls = F.l1_loss(sz[i, :, yy, xx], size_t)
            lo = F.l1_loss(of[i, :, yy, xx], off_t)
            lg = giou_loss(boxes_at(yy, xx, sz[i, :, yy, xx], of[i, :, yy, xx]), boxes_at(yy, xx, size_t, off_t))
        else:
            ls = lo = lg = torch.zeros(())
        loss = lh + cfg["size_weight"] * ls + cfg["offset_weight"] * lo + cfg.get("giou_weight", 0.0) * lg
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        if step % 25 == 0 or step == steps:
            rate = step * bs / (time.time() - t0)
            log.write(f"{step},{epoch},{sched.get_last_lr()[0]:.6f},{loss.item():.5f},{lh.item():.5f},{ls.item():.5f},{lo.item():.5f},{lg.item():.5f},{rate:.1f}\n")
            log.flush()
            eta = (steps - step) * bs / rate
            print(f"step {step}/{steps} epoch {epoch + 1}/{epochs} loss {loss.item():.3f} (heat {lh.item():.3f} size {ls.item():.3f} offset {lo.item():.3f} giou {lg.item():.3f}) {rate:.0f} img/s, {eta / 60:.1f} min left", flush=True)
    train_seconds = time.time() - t0
    net.eval()
    # The PyTorch weights too (not committed: the ONNX graph is what roep runs), so a later run
    # can fine-tune instead of starting over.
    torch.save(net.state_dict(), os.path.join(args.out, "weights.pt"))
    export(net, os.path.join(args.out, "model.onnx"))
    metrics = {"train_seconds": round(train_seconds, 1), "steps": step, "images_seen": step * bs,
               "note": "the validation sets also chose the per-class thresholds; roep detect-eval on unseen seeds is the real test"}
    if args.smoke:
        val = [(px[:64], ob[:64]) for px, ob in val]
    finish(args.out, cfg, val, cats, supercats, metrics, cfg.get("threads", 2))
    print(f"wrote {args.out} in {train_seconds / 60:.1f} min of training")


if __name__ == "__main__":
    main()
