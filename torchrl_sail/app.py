"""The Hydra entry point: ``sail`` and ``python -m torchrl_sail``.

Examples::

    sail                                        # short racetrack SAIL run
    sail domain=racetrack algo=sail seed=1      # the paper's setting
    sail domain=racetrack algo=supervised
    sail domain=bipedal algo=sail mode=eval eval.episodes=1000   # shipped walker checkpoints
    sail trainer.iterations=50 hydra.run.dir=/tmp/run
"""
from __future__ import annotations

import json
import logging
import os
import sys

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from .utils.io import atomic_json_dump

log = logging.getLogger("torchrl_sail")

_ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")
if not OmegaConf.has_resolver("sail_asset"):
    # ${sail_asset:walker/bc_policy.pt}: a file shipped inside the package, wherever it is installed
    OmegaConf.register_new_resolver("sail_asset", lambda name: os.path.join(_ASSETS, name))

__all__ = ["main", "run_app"]


def _run_dir() -> str:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.output_dir
    except Exception:  # noqa: BLE001 - outside Hydra: current directory
        return os.getcwd()


LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")


def _make_logger(cfg: DictConfig, run_dir: str):
    """TorchRL's CSV logger by default; TensorBoard and W&B (offline) as optional extras."""
    backend = cfg.logger.backend
    if backend in (None, "none"):
        return None
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        return CSVLogger(exp_name="logs", log_dir=run_dir)
    if backend == "tensorboard":
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ImportError("logger.backend=tensorboard needs: pip install 'torchrl-sail[tensorboard]'") from None
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        return TensorboardLogger(exp_name="tensorboard", log_dir=run_dir)
    if backend == "wandb":
        try:
            import wandb  # noqa: F401
        except ImportError:
            raise ImportError("logger.backend=wandb needs: pip install 'torchrl-sail[wandb]'") from None
        from torchrl.record.loggers.wandb import WandbLogger

        return WandbLogger(exp_name=str(cfg.logger.get("exp_name") or "sail"), save_dir=run_dir,
                           project=str(cfg.logger.get("project") or "torchrl-sail"), offline=True)
    raise ValueError(f"logger.backend={backend!r} is not one of: {', '.join(LOGGER_BACKENDS)}")


def run_app(cfg: DictConfig, run_dir: str) -> dict:
    """Run the experiment ``cfg`` describes, writing results into ``run_dir``."""
    torch.set_num_threads(1)
    os.makedirs(run_dir, exist_ok=True)
    if cfg.mode not in ("train", "eval"):
        raise ValueError(f"mode={cfg.mode!r} is not one of: train, eval")
    logger = _make_logger(cfg, run_dir)
    name = cfg.domain.name
    if name == "racetrack":
        from .experiments import racetrack

        if cfg.mode != "train":
            raise ValueError("mode=eval is for domains with shipped checkpoints; the racetrack trains in minutes")
        results = racetrack.run(cfg, run_dir, logger=logger)
        if results.get("status") != "diverged":
            fig = os.path.join(run_dir, "fig1.png")
            from .plots import plot_fig1

            plot_fig1(results, fig)
            results["figure"] = fig
    elif name == "bipedal":
        from .experiments import bipedal

        results = bipedal.run(cfg, run_dir, logger=logger)
        if cfg.mode == "train":
            fig = os.path.join(run_dir, "fig3.png")
            from .plots import plot_fig3

            plot_fig3(results, fig)
            results["figure"] = fig
    elif name == "gym":
        from .experiments import gym as gym_experiment

        if cfg.mode != "train":
            raise ValueError("mode=eval is not available on domain=gym yet")
        results = gym_experiment.run(cfg, run_dir, logger=logger)
    else:
        raise ValueError(f"domain.name={name!r} is not one of: racetrack, bipedal, gym")
    results["config"] = OmegaConf.to_container(cfg, resolve=True)
    out = os.path.join(run_dir, "results.json")
    atomic_json_dump(results, out)
    summary = {k: {m: round(v[m], 3) for m in ("score_mean", "score_std", "optimal_action_mass_all",
                                               "optimal_action_mass_visited", "return_mean", "return_std",
                                               "failure_rate") if m in v}
               for k, v in results["policies"].items()}
    print(json.dumps(summary))
    print(f"results: {out}")
    if "figure" in results:
        print(f"figure:  {results['figure']}")
    if results.get("status") == "diverged":
        print(f"error: training stopped: {results['error']}; last good checkpoint: {results['checkpoint']}",
              file=sys.stderr)
        raise SystemExit(1)
    return results


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def _hydra_main(cfg: DictConfig) -> None:
    run_app(cfg, _run_dir())


def main() -> None:
    """Console script ``sail``."""
    _hydra_main()


if __name__ == "__main__":
    main()
