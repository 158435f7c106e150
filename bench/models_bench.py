"""Perception model cost on this CPU: GFLOP/frame, inference and training frames/s.

    python bench/models_bench.py [--threads 2]

Medians of a few timed batches after a warm-up; numbers depend on what else runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from rich.console import Console
from rich.table import Table

from pipelines.models.affordance import AffordanceConfig, AffordanceHead, affordance_loss
from pipelines.models.slot_attention import SlotAutoencoder, SlotConfig, flops_per_frame
from pipelines.models.vae import MLPVAE, ConvVAE, ConvVAEConfig, MLPVAEConfig, vae_loss


def _rate(fn, batch: int, repeats: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return batch / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    b = 32
    cases = {
        "slots (64 px, K=8, D=128)": (SlotAutoencoder(SlotConfig(decoder_channels=32)), torch.rand(b, 3, 64, 64),
                                      lambda m, x: ((m(x).recon - x) ** 2).mean()),
        "affordance head (D=128)": (AffordanceHead(AffordanceConfig()), torch.randn(b, 128),
                                    lambda m, x: affordance_loss(m(x), torch.zeros(len(x), 5))),
        "mlp VAE (48 px mask, 7 latents)": (MLPVAE(MLPVAEConfig()), (torch.rand(b, 1, 48, 48) > 0.9).float(),
                                            lambda m, x: vae_loss(m(x), x).total),
        "conv VAE (64 px, 32 latents)": (ConvVAE(ConvVAEConfig()), torch.rand(b, 3, 64, 64),
                                         lambda m, x: vae_loss(m(x), x).total),
    }
    table = Table(title=f"Model cost, batch {b}, {args.threads} threads")
    for col in ("model", "params", "GFLOP/frame", "inference frames/s", "training frames/s"):
        table.add_column(col)
    for name, (model, x, loss_fn) in cases.items():
        opt = torch.optim.Adam(model.parameters(), 1e-3)

        def infer(model=model, x=x) -> None:
            model.eval()
            with torch.no_grad():
                model(x)

        def train(model=model, x=x, loss_fn=loss_fn, opt=opt) -> None:
            model.train()
            opt.zero_grad()
            loss_fn(model, x).backward()
            opt.step()

        flops = flops_per_frame(model) / 1e9 if isinstance(model, SlotAutoencoder) else float("nan")
        params = sum(p.numel() for p in model.parameters())
        table.add_row(name, f"{params:,}", f"{flops:.3f}" if flops == flops else "-",
                      f"{_rate(infer, b):.0f}", f"{_rate(train, b):.0f}")
    Console().print(table)


if __name__ == "__main__":
    main()
