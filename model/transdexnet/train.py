"""Training: python -m transdexnet.train --config tiny|light|full|FILE.json --data DIR --out RUN

Defaults are the paper's: AdamW, lr 1e-4, batch 32, 200 epochs. CUDA when present. Each epoch writes
RUN/ckpt.pt (model, optimiser, epoch, RNG state, config), a row of RUN/log.csv and RUN/loss.png;
--resume continues from RUN/ckpt.pt. Seeds fix the initial weights, the data order and the robot views.
"""

from __future__ import annotations

import argparse
import csv
import json
import random
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from . import __version__
from .data import N_VIEWS, ShardDataset, ShardSampler, images_to_input
from .losses import LossWeights, TransDexLoss
from .model import VARIANTS, build, count_parameters, inference_parameters, load_config
from .spec import load_joint_table

LOG_FIELDS = ["epoch", "step", "seconds", "train_total", "train_joint_human", "train_joint_robot",
              "train_consistency", "train_physical_human", "train_physical_robot", "val_joint_mse", "val_mae_rad"]


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m transdexnet.train", description=__doc__.splitlines()[0])
    p.add_argument("--config", default="full", help="tiny, light, full or a JSON file of model config fields")
    p.add_argument("--variant", choices=VARIANTS, help="override the config's variant (default pre-align-shared)")
    p.add_argument("--data", required=True, type=Path, help="dataset directory (meta.json, train/, val/)")
    p.add_argument("--out", required=True, type=Path, help="run directory (checkpoint, log.csv, loss.png)")
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--weight-decay", type=float, default=0.05)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--query-init-std", type=float, metavar="STD",
                   help="draw the decoders' joint queries from N(0, STD^2) instead of the model's N(0, 0.02^2) "
                   "(1 is DETR's: the joints start distinguishable and the decoder leaves its symmetric "
                   "plateau sooner; docs/TRANSDEXNET.md, Training)")
    p.add_argument("--weights", type=json.loads, default={}, help='loss weights as JSON, e.g. {"consistency": 0.5}')
    p.add_argument("--max-steps", type=int, help="stop after this many optimiser steps in total")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (decode shards in parallel)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def reinit_queries(net, std: float) -> None:
    """The joint queries are the decoder's only per-joint input. At the model's 0.02 they are small
    against the image features every query receives alike, so all 22 outputs start as nearly the same
    function of the image and training first sits on a plateau that fits only the label means."""
    if not std > 0:
        raise SystemExit(f"--query-init-std {std}: must be positive")
    with torch.no_grad():
        for branch in (net.human, net.robot):
            if branch is not None:
                branch.decoder.queries.normal_(0.0, std)


def batch_inputs(batch: dict, device, view_gen: torch.Generator | None):
    """u8 batch -> float inputs in [0,1]; one of the nine robot views per sample (seeded choice; view 0
    when view_gen is None)."""
    human = images_to_input(batch["human"]).to(device)
    robot = None
    if "robot" in batch:
        n = batch["robot"].shape[0]
        views = torch.randint(0, N_VIEWS, (n,), generator=view_gen) if view_gen is not None else torch.zeros(n, dtype=torch.long)
        robot = images_to_input(batch["robot"][torch.arange(n), views]).to(device)
    return human, robot, batch["joints"].to(device)


@torch.no_grad()
def validate(net, loader, device) -> dict:
    net.eval()
    se, ae, n = 0.0, 0.0, 0
    for batch in loader:
        human, robot, truth = batch_inputs(batch, device, None)
        domain = net.inference_domain
        pred = net.branch(domain, human if domain == "human" else robot)[0]
        se += float(((pred - truth) ** 2).sum())
        ae += float((pred - truth).abs().sum())
        n += truth.numel()
    net.train()
    return {"val_joint_mse": se / n, "val_mae_rad": ae / n} if n else {}


def plot_losses(log_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(log_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    epochs = [int(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key in LOG_FIELDS[3:]:
        vals = [float(r[key]) if r.get(key) not in (None, "") else np.nan for r in rows]
        if not np.all(np.isnan(vals)):
            ax.plot(epochs, vals, marker="." if len(rows) < 30 else None, label=key)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def train(args) -> dict:
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = load_config(args.config, args.variant)
    weights = replace(LossWeights(), **args.weights)
    joints = load_joint_table()
    device = torch.device(args.device)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "ckpt.pt"
    log_path = out / "log.csv"

    seed_everything(args.seed)
    net = build(cfg).to(device)
    if args.query_init_std is not None and not args.resume:
        reinit_queries(net, args.query_init_std)
    loss_fn = TransDexLoss(joints, weights).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    train_set = ShardDataset(args.data, "train", joints, load_robot=cfg.has_robot)
    # A small build may have no validation source: train without the validation columns then.
    has_val = any((args.data / "val").glob("shard-*.npz"))
    val_set = ShardDataset(args.data, "val", joints, load_robot=not cfg.has_human) if has_val else []
    if not has_val:
        print(f"{args.data / 'val'}: no shards, training without validation", file=sys.stderr)
    sampler = ShardSampler(train_set, args.seed)
    loader = DataLoader(train_set, batch_size=args.batch_size, sampler=sampler, drop_last=False,
                        num_workers=args.workers, pin_memory=device.type == "cuda")
    val_loader = DataLoader(val_set, batch_size=args.batch_size)
    view_gen = torch.Generator().manual_seed(args.seed + 1)

    start_epoch, step = 0, 0
    if args.resume:
        if not ckpt_path.is_file():
            raise SystemExit(f"--resume: {ckpt_path} does not exist")
        # Loaded on the CPU: the RNG states must stay CPU tensors; load_state_dict moves the weights and
        # the optimiser state to the model's device.
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ck["config"] != cfg.to_dict():
            raise SystemExit(f"--resume: {ckpt_path} was trained with config {ck['config']}, not {cfg.to_dict()}")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        start_epoch, step = ck["epoch"], ck["step"]
        torch.set_rng_state(ck["rng"]["torch"])
        view_gen.set_state(ck["rng"]["views"])
    elif log_path.exists():
        log_path.unlink()

    meta = {"config": cfg.to_dict(), "loss_weights": weights.to_dict(), "lr": args.lr, "batch_size": args.batch_size,
            "epochs": args.epochs, "seed": args.seed, "data": str(args.data), "device": str(device),
            "parameters": count_parameters(net), "inference_parameters": inference_parameters(net),
            "transdexnet_version": __version__}
    if args.query_init_std is not None:
        meta["query_init_std"] = args.query_init_std
    (out / "run.json").write_text(json.dumps(meta, indent=1) + "\n")

    new_log = not log_path.exists()
    history = []
    net.train()
    t0 = time.monotonic()
    with open(log_path, "a", newline="") as logf:
        writer = csv.DictWriter(logf, fieldnames=LOG_FIELDS)
        if new_log:
            writer.writeheader()
        for epoch in range(start_epoch, args.epochs):
            sampler.set_epoch(epoch)
            sums: dict[str, float] = {}
            batches = 0
            bar = tqdm(loader, desc=f"epoch {epoch + 1}/{args.epochs}", disable=args.no_progress, leave=False)
            for batch in bar:
                human, robot, truth = batch_inputs(batch, device, view_gen)
                out_ = net(human if cfg.has_human else None, robot if cfg.has_robot else None)
                loss, terms = loss_fn(out_, truth)
                if not torch.isfinite(loss):
                    raise SystemExit(f"epoch {epoch + 1} step {step}: loss is {float(loss)}; stopping (try a lower --lr)")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                batches += 1
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + v
                history.append(terms["total"])
                bar.set_postfix(loss=f"{terms['total']:.4f}")
                if args.max_steps and step >= args.max_steps:
                    break
            row = {"epoch": epoch + 1, "step": step, "seconds": round(time.monotonic() - t0, 3)}
            row.update({f"train_{k}": v / batches for k, v in sums.items()})
            row.update(validate(net, val_loader, device))
            writer.writerow(row)
            logf.flush()
            torch.save(
                {"model": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1, "step": step,
                 "config": cfg.to_dict(), "loss_weights": weights.to_dict(), "joint_names": list(joints.names),
                 "rng": {"torch": torch.get_rng_state(), "views": view_gen.get_state()},
                 "transdexnet_version": __version__},
                ckpt_path,
            )
            if not args.no_progress:
                tqdm.write(" ".join(f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
            if args.max_steps and step >= args.max_steps:
                break
    plot_losses(log_path, out / "loss.png")
    return {"step_losses": history, "steps": step, "checkpoint": ckpt_path}


def main(argv=None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
