"""Training throughput of the paper's Koopman architecture, against this machine's matmul rate.

    python bench/train.py [--threads T] [--devices cpu,cuda] [--horizon 10] [--batch 1000] [--steps 20]
                          [--kinds proposed,dkac,dkuc]

On every device present (the CPU, and CUDA when torch sees it; ``--devices`` picks) and
for each model kind: Adam steps on random windows (B = batch windows of N_p + 1 states),
timed after warm-up -> training windows/s and the achieved FLOP rate, where the FLOPs are
counted from the layer shapes (2 m k n per (m x k) @ (k x n) product; backward = 2 x
forward). The reference is the same products -- every Linear layer's forward and its two
backward matmuls at the batch sizes training uses -- run back to back with torch.matmul;
the ratio achieved / matmul says how much of the machine's dense-matmul rate training
gets (the rest: element-wise ops, autograd and optimiser overhead). Each device is
compared with its own matmul rate. On CUDA every timing ends with a synchronize, and the
rate is TF32-off fp32 (torch's default). ``--threads`` (default: the cores this process
may use, as ``wncs train``) sets torch's CPU threads. Prints one table.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn

from wncs_mj.koopman.models import KoopmanConfig, KoopmanModel


def linear_applications(model: KoopmanModel, horizon: int, batch: int) -> list[tuple[int, int, int]]:
    """(rows m, in k, out n) of every Linear product in one training step's forward pass."""
    apps: list[tuple[int, int, int]] = []

    def mlp_apps(net: nn.Module | None, rows: int) -> None:
        if net is None:
            return
        for layer in net:
            if isinstance(layer, nn.Linear):
                apps.append((rows, layer.in_features, layer.out_features))

    Np, B = horizon, batch
    mlp_apps(model.state_encoder, B * (Np + 1))  # x_0 for the rollout + targets x_1..x_Np
    if model.kind == "proposed":
        mlp_apps(model.control_encoder, B * Np * 2)  # rollout + reconstruction
        mlp_apps(model.control_decoder, B * Np)
    elif model.kind == "dkac":
        mlp_apps(model.gain_net, B * Np)
    apps.append((B * Np, model.q, model.q))  # K_x
    apps.append((B * Np, model.q_control, model.q))  # K_u
    return apps


def flops(apps: list[tuple[int, int, int]]) -> float:
    """Forward + backward FLOPs (backward = 2 x forward)."""
    return 3.0 * sum(2.0 * m * k * n for m, k, n in apps)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_training(
    kind: str, horizon: int, batch: int, steps: int, gen: torch.Generator, device: torch.device
) -> tuple[float, float]:
    """(seconds per Adam step on ``device``, FLOPs per step)."""
    cfg = KoopmanConfig(kind, 4, 2)  # paper's NN table: latent 20, hidden 128-128-128
    model = KoopmanModel(cfg, seed=0).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.randn(batch, horizon + 1, 4, generator=gen).to(device)
    u = torch.randn(batch, horizon, 2, generator=gen).to(device)

    def step() -> None:
        loss, _ = model.loss(x, u)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(3):
        step()
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    _sync(device)
    dt = (time.perf_counter() - t0) / steps
    return dt, flops(linear_applications(model, horizon, batch))


def time_matmuls(apps: list[tuple[int, int, int]], repeats: int, gen: torch.Generator, device: torch.device) -> float:
    """Seconds for the forward and both backward products of every application, once, on ``device``."""
    mats = []
    for m, k, n in apps:
        a = torch.randn(m, k, generator=gen).to(device)
        w = torch.randn(k, n, generator=gen).to(device)
        g = torch.randn(m, n, generator=gen).to(device)
        mats.append((a, w, g))

    def run() -> None:
        for a, w, g in mats:
            torch.matmul(a, w)  # forward
            torch.matmul(g, w.T)  # grad input
            torch.matmul(a.T, g)  # grad weight

    run()
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(repeats):
        run()
    _sync(device)
    return (time.perf_counter() - t0) / repeats


def present_devices() -> list[str]:
    """``cpu``, plus ``cuda`` when torch sees a CUDA device."""
    return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def device_label(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu x{torch.get_num_threads()}"


def main() -> None:
    from wncs_apps.training.train import available_cores, resolve_device

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=available_cores())
    ap.add_argument("--devices", default=",".join(present_devices()), help="comma list of cpu, cuda")
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--kinds", default="proposed,dkac,dkuc")
    args = ap.parse_args()
    devices = [resolve_device(d) for d in args.devices.split(",")]
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(0)
    print(f"torch {torch.__version__}, {args.threads} CPU thread(s), batch {args.batch} windows, N_p {args.horizon}")
    header = (f"| {'device':22s} | {'model':8s} | {'s/step':>7s} | {'windows/s':>9s} | {'transitions/s':>13s} | "
              f"{'GFLOP/step':>10s} | {'train GFLOP/s':>13s} | {'matmul GFLOP/s':>14s} | {'ratio':>5s} |")
    print(header)
    print("|" + "|".join("-" * (len(c)) for c in header.split("|")[1:-1]) + "|")
    for device in devices:
        for kind in args.kinds.split(","):
            dt, fl = time_training(kind, args.horizon, args.batch, args.steps, gen, device)
            model = KoopmanModel(KoopmanConfig(kind, 4, 2), seed=0)
            apps = linear_applications(model, args.horizon, args.batch)
            mm = time_matmuls(apps, max(3, args.steps // 2), gen, device)
            train_rate, mm_rate = fl / dt / 1e9, fl / mm / 1e9
            print(f"| {device_label(device)[:22]:22s} | {kind:8s} | {dt:7.3f} | {args.batch / dt:9.0f} | "
                  f"{args.batch * args.horizon / dt:13.0f} | {fl / 1e9:10.2f} | {train_rate:13.1f} | "
                  f"{mm_rate:14.1f} | {train_rate / mm_rate:5.2f} |")


if __name__ == "__main__":
    main()
