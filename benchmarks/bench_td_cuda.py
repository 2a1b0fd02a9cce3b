"""The walker's TD step on a CUDA device: eager, recorded as a CUDA graph, and with autograd, beside the CPU.

The step of ``bench_td_neural.py`` (minibatch 16, ``f`` = 24-80-80-2904 with input
standardisation, RMSprop lr 1e-4, the paper's 24-100-4 Gaussian policy for the scores),
called the way the trainer calls it: one walker iteration's 1,520 transitions per call.

* ``FlatMLPTD on the CPU`` (**the reference**, one torch thread): the trainer's default here;
* ``FlatMLPTD on cuda``: the same updater with ``f`` and the batch on the GPU, eager
  (a few dozen kernel launches per minibatch);
* ``FlatMLPTD(cuda_graph=True) on cuda``: each full minibatch's step replayed as one
  recorded CUDA graph (``algo.td_cuda_graph=true``);
* ``MinibatchTD + torch.optim.RMSprop on cuda``: the autograd step (the loss and a torch
  optimiser per minibatch, what the README path does by hand).

Each GPU variant ends with ``torch.cuda.synchronize()`` inside its timed call. Before
timing, the recorded and the eager GPU updaters run the same three iterations from the
same ``f``; the run stops if their weights differ by more than 1e-4 (float32; the recorded
step reads its learning rate from a tensor, so the two round differently).

Run: ``python benchmarks/bench_td_cuda.py [--repeats N] [--device cuda:0]``. Without a CUDA
device it says so and exits; ``--device cpu`` runs the same code with every variant on the CPU
(a check of the script, not a measurement).
"""
from __future__ import annotations

import argparse
import copy
import sys

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import interleaved, machine_line, print_table
from bench_td_neural import ACT, ITER, MB, OBS, STD, make_batches

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import FlatMLPTD, MinibatchTD


def make_f(P: int, device: torch.device, seed: int = 1):
    torch.manual_seed(seed)
    f = make_mlp_grad_net(OBS, P, hidden=(80, 80), input_norm=True, zero_last=False)
    return f.to(device)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--device", default="cuda")
    args = p.parse_args()
    print(machine_line())
    print(f"command: python benchmarks/bench_td_cuda.py {' '.join(sys.argv[1:])}")
    dev = torch.device(args.device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        print("no CUDA device on this machine: nothing to measure (--device cpu runs the script's code on the CPU)")
        return
    torch.set_num_threads(1)

    def sync(device):
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    print(f"device: {torch.cuda.get_device_name(dev) if dev.type == 'cuda' else 'cpu (a dry run)'}, "
          f"torch {torch.__version__}")
    torch.manual_seed(0)
    actor_cpu = make_gaussian_actor(OBS, ACT, hidden=(100,), std=STD)
    actor_gpu = copy.deepcopy(actor_cpu).to(dev)
    P = num_parameters(actor_cpu)
    batch_cpu = torch.cat(make_batches(ITER // MB, MB, torch.Generator().manual_seed(0)))  # bench_td_neural's iteration
    batch_gpu = batch_cpu.to(dev)

    # the recorded step must compute the eager one's update
    fs, ups = [], []
    for graph in (False, True):
        f = make_f(P, dev)
        fs.append(f)
        ups.append(FlatMLPTD(StateDistGradLoss(f, actor_gpu), lr=1e-4, minibatch=MB, cuda_graph=graph))
    for _ in range(3):
        for u in ups:
            u(batch_gpu)
            u.end_iteration()
    diff = max((a - b).abs().max().item() for a, b in zip(fs[0].parameters(), fs[1].parameters()))
    print(f"agreement: FlatMLPTD(cuda_graph=True) vs eager on {dev} after 3 iterations: max weight difference {diff:.1e}")
    if diff > 1e-4:
        raise SystemExit("the recorded step disagrees with the eager one: the timings would be meaningless")

    def flat_variant(device, batch, actor, **kw):
        updater = FlatMLPTD(StateDistGradLoss(make_f(P, device), actor), lr=1e-4, minibatch=MB, **kw)

        def run():
            updater(batch)
            updater.end_iteration()
            sync(device)
            return ITER

        return run

    readme_loss = StateDistGradLoss(make_f(P, dev), actor_gpu)
    readme = MinibatchTD(readme_loss, torch.optim.RMSprop(readme_loss.parameters(), lr=1e-4), minibatch=MB)

    def readme_run():
        readme(batch_gpu)
        readme.end_iteration()
        sync(dev)
        return ITER

    variants = {
        "FlatMLPTD on the CPU (reference)": flat_variant(torch.device("cpu"), batch_cpu, actor_cpu),
        f"FlatMLPTD on {dev}": flat_variant(dev, batch_gpu, actor_gpu),
        f"FlatMLPTD(cuda_graph=True) on {dev}": flat_variant(dev, batch_gpu, actor_gpu, cuda_graph=True),
        f"MinibatchTD + torch.optim.RMSprop (autograd) on {dev}": readme_run,
    }
    rates = interleaved(variants, args.repeats)
    med = print_table(f"TD step at minibatch {MB}, one walker iteration ({ITER} transitions) per call", rates,
                      "FlatMLPTD on the CPU (reference)", "transitions/s")
    for n, r in med.items():
        print(f"  {n:<56}{MB / r * 1e3:7.3f} ms per step")
    print(machine_line())


if __name__ == "__main__":
    main()
