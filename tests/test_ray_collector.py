"""domain.collector=ray: TorchRL's Ray collector in sync mode keeps every walker's frames in order.

Needs the optional ``[ray]`` extra; skipped without it. Ray runs locally with 2 CPUs.
"""
from __future__ import annotations

import pytest
import torch

ray = pytest.importorskip("ray")

from torchrl_sail.domains.walker import make_exploration_policy, make_walker_collector, make_walker_policy  # noqa: E402

RAY_INIT = {"num_cpus": 2, "include_dashboard": False}


@pytest.fixture
def file_system_sharing():
    """Worker processes share tensors through files, as the ``sail`` entry point sets it up."""
    old = torch.multiprocessing.get_sharing_strategy()
    torch.multiprocessing.set_sharing_strategy("file_system")
    yield
    torch.multiprocessing.set_sharing_strategy(old)


def _batches(actor, collector, n):
    """``n`` batches, then one more after the policy's weights changed and were sent to the workers."""
    it = iter(collector)
    out = [next(it).clone() for _ in range(n)]
    with torch.no_grad():
        last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.fill_(5.0)  # every torque far above the action bound
    collector.update_policy_weights_()
    out.append(next(it).clone())
    collector.shutdown()
    return out


def test_ray_sync_batches_equal_multisync_and_continue_each_env(file_system_sharing):
    kw = dict(workers=2, seed=3, steps_per_batch=6)
    torch.manual_seed(0)
    actor = make_walker_policy(std=0.1)
    ray_batches = _batches(actor, make_walker_collector(make_exploration_policy(actor, 8, seed=1), 4, backend="ray",
                                                        ray_init_config=RAY_INIT, **kw), 3)
    torch.manual_seed(0)
    actor = make_walker_policy(std=0.1)
    proc_batches = _batches(actor, make_walker_collector(make_exploration_policy(actor, 8, seed=1), 4, **kw), 3)
    # the new weights reached every worker: the last batch's actions sit at loc = 5, not near BC's
    for batches in (ray_batches, proc_batches):
        assert batches[-2]["action"].abs().mean() < 2.0
        assert batches[-1]["action"].mean() > 4.0
    for rb, pb in zip(ray_batches, proc_batches):
        assert rb.batch_size == pb.batch_size == torch.Size([2, 2, 6])  # [workers, envs per worker, steps]
        torch.testing.assert_close(rb["observation"], pb["observation"])
        torch.testing.assert_close(rb["action"], pb["action"])
    # each env's next batch starts where its last one ended (or at a reset): the restart link's premise
    for prev, nxt in zip(ray_batches, ray_batches[1:]):
        last_next = prev["next", "observation"][..., -1, :]
        first = nxt["observation"][..., 0, :]
        done = prev["next", "done"][..., -1, 0]
        assert torch.equal(first[~done], last_next[~done])


def test_sail_app_runs_with_the_ray_collector(tmp_path, file_system_sharing):
    from test_config import QUIET, WALKER_SMALL, typed

    from torchrl_sail.app import run_experiment

    cfg = typed(*WALKER_SMALL, "algo=sail", "domain.collector=ray", "domain.collector_workers=2", "domain.num_envs=2",
                "trainer.eval_interval=0", "trainer.checkpoint_interval=0", "trainer.iterations=2",
                "algo.episodes_per_iteration=null", "domain.steps_per_batch=10", "domain.train_eval_episodes=1", *QUIET)
    results = run_experiment(cfg, str(tmp_path), logger=None)
    assert results["timings"]["iterations"] == 2
    assert results["timings"]["frames"] == 2 * 2 * cfg.domain.steps_per_batch
    assert not ray.is_initialized()  # the collector's lease shut the local Ray down
