"""Train the lane network on simulator-rendered frames (``python -m lanenav_gym.perception.train``).

Data recipe: frames rendered on the fly (never stored) from the training tracks (``scenes.TRAIN_TRACKS``:
the ``ai-formula`` course in four variants and 12 procedural marked tracks), robot poses uniform along the
track with lateral offset +-0.7 m and heading error +-0.15 rad (20 % of frames twice that, 10 % just before
zebra crossings / stop lines as hard negatives), the domain-randomisation effects preset (shadows, glare,
exposure, colour, blur, noise, faded paint, a pool of 24 perturbed cameras). Targets: the label map's lane
lines (zebras and stop lines are background) as area fractions at the network resolution; pixels beyond
30 m and the sky are ignored. Loss: cross-entropy (2 classes, soft targets) + (1 - soft IoU) as in the
thesis (differentiable IoU). AdamW, one-cycle learning rate over the time budget, seeded.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from lanenav_gym.errors import ConfigError


def _batch(sampler, rng: np.random.Generator, n: int, box):
    from lanenav_gym.perception.preprocess import letterbox, normalise, soft_target

    xs, ts, vs = [], [], []
    for _ in range(n):
        fr, *_ = sampler.sample(rng)
        img = fr.image
        lab = fr.label
        if rng.random() < 0.5:  # horizontal flip (mirror world): lanes stay lanes
            img, lab = img[:, ::-1], lab[:, ::-1]
        xs.append(letterbox(np.ascontiguousarray(img), box))
        t, v = soft_target(np.ascontiguousarray(lab), box)
        ts.append(t)
        vs.append(v)
    return normalise(np.stack(xs)), np.stack(ts), np.stack(vs)


def lane_loss(logits, target, valid, iou_weight: float = 1.0):
    """CE (soft 2-class targets, ignored pixels masked) + iou_weight * (1 - soft IoU of the lane class)."""
    import torch
    import torch.nn.functional as F

    logp = F.log_softmax(logits, dim=1)
    ce = -(target * logp[:, 1] + (1 - target) * logp[:, 0])
    ce = (ce * valid).sum() / valid.sum().clamp_min(1.0)
    p = torch.exp(logp[:, 1]) * valid
    t = target * valid
    inter = (p * t).sum()
    union = (p + t - p * t).sum()
    iou = inter / union.clamp_min(1e-6)
    return ce + iou_weight * (1.0 - iou), float(iou.detach())


def train(out: str | Path = "lanenav_gym/models/lane_net.pt", seed: int = 0, minutes: float = 18.0,
          threads: int = 1, batch: int = 16, lr: float = 4e-3, steps: int | None = None,
          tracks: Sequence[str] | None = None, widths: Sequence[int] = (8, 16, 32, 64),
          input_size: Sequence[int] = (256, 96), crop_top_frac: float = 0.44, val_frames: int = 96,
          progress: bool = True,
          log: str | Path | None = None) -> dict:
    """Train from scratch and save the weights; returns a summary dict (also stored in the file's meta).

    Args:
        out: output .pt path. seed: seeds data, layout and torch. minutes: wall-clock budget (the
            schedule spans it); ``steps`` fixes the number of optimiser steps instead (reproducible).
        threads: torch CPU threads. batch: frames per step. lr: peak AdamW learning rate.
        tracks: training track names (default ``scenes.TRAIN_TRACKS``). widths, input_size, crop_top_frac:
            architecture and input crop (see ``net.NetConfig``).
        val_frames: held-out frames (``scenes.HELDOUT_TRACKS``) scored at the end (pixel IoU at 320x200).
        progress: show a tqdm bar. log: optional JSON-lines log file of the training curve.
    """
    import torch

    from lanenav_gym.perception import scenes
    from lanenav_gym.perception.net import LaneNet, NetConfig, count_params, save
    from lanenav_gym.perception.preprocess import Letterbox

    if not (isinstance(minutes, (int, float)) and 0 < minutes <= 120):
        raise ConfigError(f"train: minutes must be in (0, 120], got {minutes!r}")
    if steps is not None and (not isinstance(steps, int) or steps < 1):
        raise ConfigError(f"train: steps must be a positive int or None, got {steps!r}")
    if not isinstance(batch, int) or not 1 <= batch <= 256:
        raise ConfigError(f"train: batch must be an int in [1, 256], got {batch!r}")
    torch.set_num_threads(int(threads))
    torch.manual_seed(int(seed))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    track_names = tuple(tracks) if tracks is not None else scenes.TRAIN_TRACKS
    sampler = scenes.FrameSampler(track_names, effects="dr", seed=int(seed))
    cfg = NetConfig(widths=tuple(int(w) for w in widths), input_width=int(input_size[0]),
                    input_height=int(input_size[1]), crop_top_frac=float(crop_top_frac))
    cam = sampler.cameras[0]
    box = Letterbox.fit(cam.width, cam.height, cfg.input_width, cfg.input_height,
                        crop_top=int(round(cfg.crop_top_frac * cam.height)))
    model = LaneNet(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    budget = 60.0 * float(minutes)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps if steps is not None else int(budget), unit="step" if steps else "s",
                   desc="lane-net", dynamic_ncols=True)
    logf = open(log, "w") if log else None
    step, images, ema_loss, ema_iou = 0, 0, None, None
    model.train()
    last_tick = 0
    while True:
        elapsed = time.perf_counter() - t0
        frac = (step / steps) if steps is not None else (elapsed / budget)
        if frac >= 1.0:
            break
        # one-cycle: warm-up 5 %, cosine decay to 2 %
        lr_now = lr * (frac / 0.05 if frac < 0.05 else 0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * (frac - 0.05) / 0.95)))
        for g in opt.param_groups:
            g["lr"] = lr_now
        x, t, v = _batch(sampler, rng, batch, box)
        logits = model(torch.from_numpy(x))
        loss, iou = lane_loss(logits, torch.from_numpy(t), torch.from_numpy(v))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        images += batch
        lv = float(loss.detach())
        ema_loss = lv if ema_loss is None else 0.95 * ema_loss + 0.05 * lv
        ema_iou = iou if ema_iou is None else 0.95 * ema_iou + 0.05 * iou
        if bar is not None:
            if steps is not None:
                bar.update(1)
            else:
                now = int(time.perf_counter() - t0)
                bar.update(max(0, min(now, int(budget)) - last_tick))
                last_tick = max(last_tick, min(now, int(budget)))
            bar.set_postfix(loss=f"{ema_loss:.3f}", soft_iou=f"{ema_iou:.3f}", lr=f"{lr_now:.1e}",
                            img_s=f"{images / max(time.perf_counter() - t0, 1e-9):.0f}")
        if logf and step % 20 == 0:
            logf.write(json.dumps({"step": step, "t": round(time.perf_counter() - t0, 1), "loss": ema_loss,
                                   "soft_iou": ema_iou, "lr": lr_now}) + "\n")
            logf.flush()
    if bar is not None:
        bar.close()
    train_s = time.perf_counter() - t0
    model.eval()
    val = validate(model, box, n=val_frames, seed=int(seed) + 1000) if val_frames else {}
    summary = {"seed": int(seed), "steps": step, "images": images, "batch": batch, "train_seconds": round(train_s, 1),
               "threads": int(threads), "lr": lr, "params": count_params(model), "input": list(input_size),
               "widths": list(cfg.widths), "tracks": list(track_names), "effects": "domain_randomisation",
               "loss": "CE + (1 - soft IoU)", "val_heldout": val, "torch": str(torch.__version__)}
    outp = Path(out)
    outp.parent.mkdir(parents=True, exist_ok=True)
    save(model, outp, meta=summary)
    summary["out"] = str(outp)
    summary["bytes"] = outp.stat().st_size
    if logf:
        logf.write(json.dumps({"summary": summary}) + "\n")
        logf.close()
    return summary


def validate(model, box, n: int = 96, seed: int = 1000, tracks: Sequence[str] | None = None) -> dict:
    """Pixel IoU / precision / recall of the lane class at the camera resolution on held-out frames."""
    import torch

    from lanenav_gym.perception import scenes
    from lanenav_gym.perception.preprocess import letterbox, normalise, unletterbox

    sampler = scenes.FrameSampler(tracks or scenes.HELDOUT_TRACKS, effects="dr", seed=seed)
    rng = np.random.default_rng(seed)
    tp = fp = fn = 0
    with torch.inference_mode():
        for _ in range(n):
            fr, *_ = sampler.sample(rng)
            x = normalise(letterbox(fr.image, box))[None]
            prob = torch.softmax(model(torch.from_numpy(x)), 1)[0, 1].numpy()
            pred = unletterbox(prob, box) > 0.5
            valid = fr.label != 255
            gt = fr.label == 1
            tp += int((pred & gt & valid).sum())
            fp += int((pred & ~gt & valid).sum())
            fn += int((~pred & gt & valid).sum())
    return {"frames": n, "iou": tp / max(tp + fp + fn, 1), "precision": tp / max(tp + fp, 1),
            "recall": tp / max(tp + fn, 1)}


def build_parser() -> argparse.ArgumentParser:
    from lanenav_gym.cli import SEED, Bounded, LanenavArgumentParser

    p = LanenavArgumentParser(prog="lanenav perception train", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="lanenav_gym/models/lane_net.pt", help="output weights (.pt)")
    p.add_argument("--seed", type=SEED, default=0, help="training seed (scenes, initial weights)")
    p.add_argument("--minutes", type=Bounded(float, 0.0, 120.0, "min", lo_open=True), default=18.0, help="wall-clock training budget")
    p.add_argument("--steps", type=Bounded(int, 1, 10**7, "steps"), default=None, help="fixed number of steps instead of --minutes")
    p.add_argument("--threads", type=Bounded(int, 1, 256), default=1, help="torch CPU threads (1: fastest on a loaded machine)")
    p.add_argument("--input", default="256x96", help="network input WxH (multiples of 16)")
    p.add_argument("--batch", type=Bounded(int, 1, 256, "frames"), default=16, help="frames per optimiser step")
    p.add_argument("--lr", type=Bounded(float, 0.0, 1.0, lo_open=True), default=4e-3, help="AdamW learning rate")
    p.add_argument("--val-frames", type=Bounded(int, 1, 10000, "frames"), default=96, help="held-out validation frames")
    p.add_argument("--log", default=None, help="JSON-lines training log")
    p.add_argument("--no-progress", action="store_true",
        help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from lanenav_gym.cli import UsageError
    from lanenav_gym.commands.common import check_output_file

    check_output_file(args.out, "--out", suffixes=(".pt",))
    check_output_file(args.log, "--log", [args.out])
    try:
        size = tuple(int(v) for v in args.input.lower().split("x"))
    except ValueError:
        size = ()
    if len(size) != 2:
        raise UsageError(f"--input must be WxH, e.g. 256x96, got {args.input!r}")
    summary = train(out=args.out, seed=args.seed, minutes=args.minutes, steps=args.steps, threads=args.threads,
                    batch=args.batch, lr=args.lr, val_frames=args.val_frames, progress=not args.no_progress,
                    log=args.log, input_size=size)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
