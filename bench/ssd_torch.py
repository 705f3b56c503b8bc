#!/usr/bin/env python3
"""The light SSD (`ssd-light-fine`, the default) in PyTorch, timed like `clickbait-edge bench`.

    python3 bench/ssd_torch.py [--threads 2] [--iters 10] [--json] [--model ssd-light|ssd300-vgg16]

Builds the same network as `SsdConfig::LightFine` (or `--model ssd-light`:
`SsdConfig::Light`) in edge/src/detect/ssd.rs (same layers, channels, heads
and 31 232 or 8732 default boxes; its parameter count and multiply-adds are
printed to check against the bench's `params` and `gmacs_per_image`) and
times, on the CPU with `--threads` threads:

- `infer_ms`: one 300x300 image, eval mode, forward + softmax (with
  `--model ssd300-vgg16`, VGG16-SSD300's, whose convolutions have biases
  and no BatchNorm, and only this, with `infer_gflops`);
- `train_step_ms`: a batch of 4 in training mode (BatchNorm on batch
  statistics), MultiBox loss (smooth L1 + cross-entropy with 3:1 hard
  negative mining) on fixed random targets, backward, one Adam step
  (lr 5e-4, betas 0.9 / 0.999, eps 1e-8). Unlike the Rust bench's round this
  excludes building and augmenting the batch and matching the priors.

With `--ops` it times each operation alone instead, at the shapes of
`clickbait-edge bench --ops` (which it runs, building the release binary
unless `--no-build`): forward, and forward + backward of the output's sum, in
PyTorch next to the CPU kernels and candle's own ops, as one Markdown table
(or JSON with `--json`).

Medians over `--iters` runs after two warm-ups, and as `train_step_min_ms`
and `infer_min_ms` the fastest runs (the least disturbed on a shared host).
On first use it creates bench/.venv and installs torch there by package
name, then re-runs itself inside it.
"""

import argparse
import json
import subprocess
import time
from pathlib import Path

from benchlib import ROOT, ensure_venv


# The backbone of SsdConfig::Light: ("conv", out, kernel, stride, padding) with
# BatchNorm and ReLU, or "source" (the activation feeds a pair of heads).
LIGHT = [
    ("conv", 16, 3, 2, 1), ("conv", 32, 3, 2, 1),  # 300 -> 150 -> 75
    ("conv", 64, 3, 2, 1), ("conv", 64, 3, 1, 1), ("conv", 64, 3, 1, 1), "source",  # 38
    ("conv", 128, 3, 2, 1), ("conv", 128, 3, 1, 1), ("conv", 128, 3, 1, 1), "source",  # 19
    ("conv", 256, 3, 2, 1), ("conv", 256, 3, 1, 1), "source",  # 10
    ("conv", 64, 1, 1, 0), ("conv", 128, 3, 2, 1), "source",  # 5
    ("conv", 64, 1, 1, 0), ("conv", 128, 3, 1, 0), "source",  # 3
    ("conv", 64, 1, 1, 0), ("conv", 128, 3, 1, 0), "source",  # 1
]
# SsdConfig::LightFine: Light with one more 75 x 75 step that feeds heads.
LIGHT_FINE = LIGHT[:2] + [("conv", 32, 3, 1, 1), "source"] + LIGHT[2:]
# The backbone of SsdConfig::Ssd300Vgg16: ("conv", out, kernel, stride,
# padding, dilation) with a bias and ReLU (no BatchNorm), ("pool", kernel,
# stride, padding, ceil), "source", or "source-l2" (conv4_3's source, L2
# normalised per pixel and scaled by 20 per channel).
def _vgg16():
    def c(out, k=3, s=1, p=1, d=1):
        return ("conv", out, k, s, p, d)
    pool = ("pool", 2, 2, 0, False)
    return [
        c(64), c(64), pool, c(128), c(128), pool, c(256), c(256), c(256), ("pool", 2, 2, 0, True),
        c(512), c(512), c(512), "source-l2", pool, c(512), c(512), c(512), ("pool", 3, 1, 1, False),
        c(1024, 3, 1, 6, 6), c(1024, 1, 1, 0), "source",  # fc6 dilated 6, fc7
        c(256, 1, 1, 0), c(512, 3, 2, 1), "source", c(128, 1, 1, 0), c(256, 3, 2, 1), "source",
        c(128, 1, 1, 0), c(256, 3, 1, 0), "source", c(128, 1, 1, 0), c(256, 3, 1, 0), "source",
    ]


VGG16 = _vgg16()
# Default boxes per cell of each source (SSD300's: ratios {2} or {2, 3});
# the finer map's first source has 4.
BOXES = [4, 6, 6, 6, 4, 4]
MODELS = {"ssd-light-fine": (LIGHT_FINE, [4] + BOXES), "ssd-light": (LIGHT, BOXES), "ssd300-vgg16": (VGG16, BOXES)}
CLASSES = 2


def build(torch, spec=LIGHT, boxes_per_source=BOXES):
    """The SSD of `spec`, with `boxes_per_source` default boxes per cell:
    LIGHT or LIGHT_FINE (convolutions with BatchNorm) or VGG16 (with biases)."""
    nn = torch.nn

    class L2Norm(nn.Module):
        def __init__(self, channels):
            super().__init__()
            self.scale = nn.Parameter(torch.full((channels,), 20.0))

        def forward(self, x):
            norm = x.pow(2).sum(1, keepdim=True).sqrt() + 1e-10
            return x / norm * self.scale.view(1, -1, 1, 1)

    class Ssd(nn.Module):
        def __init__(self):
            super().__init__()
            self.layers = nn.ModuleList()
            self.loc, self.conf = nn.ModuleList(), nn.ModuleList()
            self.sources = []
            channels = 3
            for layer in spec:
                if layer in ("source", "source-l2"):
                    boxes = boxes_per_source[len(self.loc)]
                    self.loc.append(nn.Conv2d(channels, boxes * 4, 3, padding=1))
                    self.conf.append(nn.Conv2d(channels, boxes * CLASSES, 3, padding=1))
                    self.layers.append(L2Norm(channels) if layer == "source-l2" else nn.Identity())
                    self.sources.append(len(self.layers) - 1)
                elif layer[0] == "pool":
                    _, k, s, p, ceil = layer
                    self.layers.append(nn.MaxPool2d(k, s, p, ceil_mode=ceil))
                elif spec is not VGG16:
                    _, out, k, s, p = layer
                    self.layers.append(nn.Sequential(
                        nn.Conv2d(channels, out, k, s, p, bias=False), nn.BatchNorm2d(out), nn.ReLU()))
                    channels = out
                else:
                    _, out, k, s, p, d = layer
                    self.layers.append(nn.Sequential(nn.Conv2d(channels, out, k, s, p, d), nn.ReLU()))
                    channels = out

        def forward(self, x):
            locs, confs, heads = [], [], 0
            n = x.shape[0]
            for i, layer in enumerate(self.layers):
                if i in self.sources:
                    source = layer(x)  # the L2 norm feeds the heads only
                    locs.append(self.loc[heads](source).permute(0, 2, 3, 1).reshape(n, -1, 4))
                    confs.append(self.conf[heads](source).permute(0, 2, 3, 1).reshape(n, -1, CLASSES))
                    heads += 1
                else:
                    x = layer(x)
            return torch.cat(locs, 1), torch.cat(confs, 1)

    return Ssd()


def macs(model, torch):
    """Multiply-adds of the convolutions for one 300x300 image."""
    total = 0

    def hook(module, inputs, output):
        nonlocal total
        k = module.kernel_size[0] * module.kernel_size[1]
        total += output.shape[2] * output.shape[3] * module.out_channels * module.in_channels * k

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    with torch.no_grad():
        model.eval()(torch.zeros(1, 3, 300, 300))
    for h in handles:
        h.remove()
    return total


def multibox_loss(torch, loc, conf, loc_t, labels):
    """SSD's loss: smooth L1 on positives, cross-entropy with 3:1 hard negatives."""
    f = torch.nn.functional
    pos = labels > 0
    num_pos = pos.sum()
    loss_l = f.smooth_l1_loss(loc[pos], loc_t[pos], reduction="sum")
    ce = f.cross_entropy(conf.reshape(-1, CLASSES), labels.reshape(-1), reduction="none").reshape(labels.shape)
    mining = ce.detach().clone()
    mining[pos] = 0
    rank = mining.argsort(1, descending=True).argsort(1)
    neg = rank < 3 * pos.sum(1, keepdim=True)
    loss_c = ce[pos | neg].sum()
    return (loss_l + loss_c) / num_pos.clamp(min=1)


def timings_ms(iters, fn):
    """The median and the fastest of `iters` timings of `fn` in ms, after two warm-ups."""
    for _ in range(2):
        fn()
    times = []
    for _ in range(max(iters, 1)):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    times.sort()
    return times[len(times) // 2], times[0]


def median_ms(iters, fn):
    return timings_ms(iters, fn)[0]


def op_cases(torch, model):
    """`clickbait-edge bench --ops`'s cases by name: (forward function of x,
    parameters, or None for an optimizer step)."""
    f = torch.nn.functional

    def conv(c, out, k, s, p):
        w = torch.randn(out, c, k, k, requires_grad=True)
        return lambda x: f.conv2d(x, w, stride=s, padding=p)

    dw = torch.randn(64, 1, 3, 3, requires_grad=True)
    bn = torch.nn.BatchNorm2d(64).train()
    return {
        "conv 3x3/2 3->16": conv(3, 16, 3, 2, 1),
        "conv 3x3/2 16->32": conv(16, 32, 3, 2, 1),
        "conv 3x3 64->64": conv(64, 64, 3, 1, 1),
        "conv 3x3 64->24 (heads)": conv(64, 24, 3, 1, 1),
        "conv 3x3 128->128": conv(128, 128, 3, 1, 1),
        "conv 3x3 256->256": conv(256, 256, 3, 1, 1),
        "conv 1x1 256->64": conv(256, 64, 1, 1, 0),
        "depthwise 3x3 64": lambda x: f.conv2d(x, dw, padding=1, groups=64),
        "max-pool 2x2/2 64": lambda x: f.max_pool2d(x, 2, 2),
        "max-pool 3x3/1 256": lambda x: f.max_pool2d(x, 3, 1, 1),
        "batch-norm + relu 64": lambda x: f.relu(bn(x)),
        "adam step (light SSD)": None,
    }


def time_ops(torch, model, ours, iters):
    """PyTorch's times for each of `ours` (the Rust bench's rows)."""
    cases = op_cases(torch, model)
    rows = []
    for row in ours:
        forward = cases[row["op"]]
        if forward is None:
            model.train()
            adam = torch.optim.Adam(model.parameters(), lr=5e-4, betas=(0.9, 0.999), eps=1e-8)
            loc, conf = model(torch.randn(2, 3, 300, 300))
            (loc.sum() + conf.sum()).backward()
            torch_forward, torch_train = median_ms(iters, adam.step), None
        else:
            x = torch.randn(*row["input"], requires_grad=True)

            def infer():
                with torch.no_grad():
                    forward(x)

            def train():
                forward(x).sum().backward()

            torch_forward, torch_train = median_ms(iters, infer), median_ms(iters, train)
        rows.append({**row, "torch_forward_ms": torch_forward, "torch_train_ms": torch_train})
    return rows


def print_ops(rows):
    def ms(v):
        return "-" if v is None else f"{v:.2f}"

    print("| op | input | forward ms: kernels / candle / PyTorch | forward + backward ms: kernels / candle / PyTorch |")
    print("|---|---|---|---|")
    for r in rows:
        fwd = " / ".join(ms(r[k]) for k in ("forward_ms", "candle_forward_ms", "torch_forward_ms"))
        train = " / ".join(ms(r[k]) for k in ("train_ms", "candle_train_ms", "torch_train_ms"))
        print(f"| {r['op']} | {'x'.join(map(str, r['input']))} | {fwd} | {train} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--model", choices=list(MODELS), default="ssd-light-fine",
                    help="ssd300-vgg16: inference only, as `clickbait-edge bench --model ssd300-vgg16 --infer-only`")
    ap.add_argument("--ops", action="store_true", help="time each operation alone, next to clickbait-edge bench --ops")
    ap.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "clickbait-edge",
                    help="with --ops: the clickbait-edge binary (built with cargo --release unless --no-build)")
    ap.add_argument("--no-build", action="store_true", help="use --bin as it is")
    args = ap.parse_args()
    ensure_venv(["torch"], ["torch"])
    import torch

    torch.set_num_threads(args.threads)
    if args.ops:
        if not args.no_build:
            subprocess.run(["cargo", "build", "--release", "-q", "-p", "clickbait-edge"], cwd=ROOT, check=True)
        out = subprocess.run([str(args.bin), "bench", "--ops", "--json", "--iters", str(args.iters)],
                             check=True, capture_output=True, text=True).stdout
        ours = json.loads(out)
        torch.manual_seed(0)
        rows = time_ops(torch, build(torch), ours["ops"], args.iters)
        if args.json:
            print(json.dumps({"threads": args.threads, "framework": f"torch {torch.__version__}", "ops": rows}))
        else:
            print_ops(rows)
        return

    torch.manual_seed(0)
    model = build(torch, *MODELS[args.model])
    params = sum(p.numel() for p in model.parameters())
    gmacs = macs(model, torch) / 1e9

    frame = torch.randn(1, 3, 300, 300)
    model.eval()

    def infer():
        with torch.no_grad():
            _, conf = model(frame)
            conf.softmax(-1)

    infer_ms, infer_min_ms = timings_ms(args.iters, infer)
    result = {
        "model": args.model, "framework": f"torch {torch.__version__}", "threads": args.threads,
        "params": params, "gmacs_per_image": gmacs, "infer_ms": infer_ms, "infer_min_ms": infer_min_ms,
        # Two FLOPs per multiply-add, as the Rust bench's figure.
        "infer_gflops": 2.0 * gmacs / infer_ms * 1e3, "train_step_ms": None, "train_step_min_ms": None,
    }
    if args.model == "ssd300-vgg16":
        print(json.dumps(result) if args.json else json.dumps(result, indent=2))
        return

    batch = torch.randn(4, 3, 300, 300)
    with torch.no_grad():
        priors = model(frame)[0].shape[1]
    labels = torch.zeros(4, priors, dtype=torch.long)
    labels[:, torch.randint(0, priors, (8,))] = 1
    loc_t = torch.randn(4, priors, 4)
    adam = torch.optim.Adam(model.parameters(), lr=5e-4, betas=(0.9, 0.999), eps=1e-8)
    model.train()

    def step():
        adam.zero_grad()
        loc, conf = model(batch)
        multibox_loss(torch, loc, conf, loc_t, labels).backward()
        adam.step()

    result["train_step_ms"], result["train_step_min_ms"] = timings_ms(args.iters, step)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
