"""The walker experiment: held exploration, standardised networks, policy files, the
failure-rate evaluation, the shipped demonstration and checkpoints, and the app."""
from __future__ import annotations

import json
import os

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.envs.bipedal import REACHED_END, WALKER_ORACLE_PATH, walker_fell
from torchrl_sail.domains.walker import (
    WALKER_ASSETS,
    WALKER_DEMO_PATH,
    WalkerCheckpointError,
    evaluate_failure_rate,
    gaussian_mlp,
    load_walker_demonstration,
    load_walker_policy,
    make_exploration_policy,
    make_walker_policy,
    save_walker_policy,
)
from torchrl_sail.modules import HeldGaussianExploration, Standardize, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.scores import FuncScore, GaussianMLPScore


def _step_td(n, t, loc=None, scale=0.5):
    loc = torch.zeros(n, 4) if loc is None else loc
    return TensorDict({"loc": loc.clone(), "scale": torch.full((n, 4), scale),
                       "step_count": torch.as_tensor(t).expand(n).reshape(n, 1).clone()}, [n])


# ------------------------------------------------------------ held exploration
def test_exploration_held_for_hold_frames_per_env_phase():
    mod = HeldGaussianExploration(hold=3, seed=0)
    # env 0 is at frames 0..6 of its episode; env 1 started two frames later
    actions = []
    for t in range(7):
        td = _step_td(2, 0)
        td.set("step_count", torch.tensor([[t], [max(0, t - 2)]]))
        actions.append(mod(td)["action"])
    a = torch.stack(actions, 1)  # [2, 7, 4]
    new0 = [not torch.equal(a[0, t], a[0, t - 1]) for t in range(1, 7)]
    assert new0 == [False, False, True, False, False, True]  # redrawn at frames 3 and 6
    # env 1 sits at frame 0 for t = 0, 1, 2 (each a fresh draw: a reset), then 1, 2, 3, 4
    new1 = [not torch.equal(a[1, t], a[1, t - 1]) for t in range(1, 7)]
    assert new1 == [True, True, False, False, True, False]


def test_exploration_noise_has_the_policy_scale_and_is_seeded():
    n = 20000
    a = HeldGaussianExploration(hold=8, seed=1)(_step_td(n, 0, scale=0.3))["action"]
    assert abs(float(a.std()) - 0.3) < 0.01 and abs(float(a.mean())) < 0.01
    b = HeldGaussianExploration(hold=8, seed=1)(_step_td(n, 0, scale=0.3))["action"]
    c = HeldGaussianExploration(hold=8, seed=2)(_step_td(n, 0, scale=0.3))["action"]
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_exploration_deterministic_mode_is_the_network_output():
    loc = torch.randn(5, 4)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = HeldGaussianExploration(hold=8, seed=0)(_step_td(5, 0, loc=loc))
    assert torch.equal(out["action"], loc)


def test_exploration_errors_name_the_missing_key():
    mod = HeldGaussianExploration(hold=8)
    with pytest.raises(KeyError, match="step_count"):
        mod(_step_td(2, 0).exclude("step_count"))
    with pytest.raises(KeyError, match="loc"):
        mod(_step_td(2, 0).exclude("loc"))
    with pytest.raises(ValueError, match="hold"):
        HeldGaussianExploration(hold=0)


def test_exploration_policy_on_the_walker_scores_the_sampled_action():
    """The stored action is loc + scale * z; the closed-form score uses it exactly."""
    from torchrl_sail.envs.bipedal import make_walker_env

    actor = make_walker_policy(std=0.2)
    policy = make_exploration_policy(actor, hold=8, seed=0)
    env = make_walker_env(2, seed=0)
    with torch.no_grad():
        roll = env.rollout(20, policy, break_when_any_done=False)
    torch.set_num_threads(1)
    z = (roll["action"] - roll["loc"]) / 0.2
    same = torch.isclose(z[:, 1:], z[:, :-1], atol=1e-4).all(-1)
    assert torch.equal(same, roll["step_count"][:, 1:, 0] % 8 != 0)
    flat = roll.reshape(-1)
    score = GaussianMLPScore(actor)(flat)
    assert torch.allclose(score, FuncScore(actor)(flat), atol=1e-4, rtol=1e-4)


# --------------------------------------------------------------- standardise
def test_standardize_and_closed_form_score_with_standardised_inputs():
    actor = make_gaussian_actor(3, 2, hidden=(6,), std=0.3)
    norm = gaussian_mlp(actor).input_norm
    norm.set_(torch.tensor([1.0, -2.0, 0.5]), torch.tensor([0.1, 3.0, 1e-6]))
    assert float(norm.scale[2]) == pytest.approx(1e-3)  # clamped
    td = TensorDict({"observation": torch.randn(7, 3), "action": torch.randn(7, 2)}, [7])
    assert torch.allclose(GaussianMLPScore(actor)(td), FuncScore(actor)(td), atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="shape"):
        norm.set_(torch.zeros(2), torch.ones(2))
    with pytest.raises(ValueError, match="finite"):
        norm.set_(torch.tensor([float("nan"), 0, 0]), torch.ones(3))
    assert sum(p.numel() for p in Standardize(4).parameters()) == 0


def test_policy_standardised_by_the_demonstrations():
    obs = torch.randn(200, 24) * 5 + 3
    actor = make_walker_policy(demonstrations=TensorDict({"observation": obs, "action": torch.zeros(200, 4)}, [200]))
    z = gaussian_mlp(actor).standardize(obs)
    assert torch.allclose(z.mean(0), torch.zeros(24), atol=1e-4)
    assert torch.allclose(z.std(0), torch.ones(24), atol=1e-4)


def test_grad_net_with_input_norm():
    f = make_mlp_grad_net(4, 10, (8,), input_norm=True)
    f.module[0].set_(torch.full((4,), 2.0), torch.full((4,), 4.0))
    x = torch.randn(3, 4)
    with torch.no_grad():
        f.module[1][-1].weight.normal_()
        out = f(TensorDict({"observation": x}, [3]))["state_dist_grad"]
        assert torch.allclose(out, f.module[1]((x - 2.0) / 4.0))
    assert f.module.out_features == 10


# ----------------------------------------------------------------- files
def test_walker_policy_file_round_trip_and_errors(tmp_path):
    actor = make_walker_policy(std=0.15)
    gaussian_mlp(actor).input_norm.set_(torch.randn(24), torch.rand(24) + 0.5)
    path = str(tmp_path / "p.pt")
    save_walker_policy(actor, path, note="x")
    back, meta = load_walker_policy(path)
    obs = torch.randn(5, 24)
    with torch.no_grad():
        assert torch.equal(gaussian_mlp(back)(obs)[0], gaussian_mlp(actor)(obs)[0])
        assert torch.allclose(gaussian_mlp(back)(obs)[1], torch.full((5, 4), 0.15))
    assert meta == {"note": "x"}
    with pytest.raises(WalkerCheckpointError, match="no walker policy"):
        load_walker_policy(str(tmp_path / "missing.pt"))
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(WalkerCheckpointError, match="bad.pt is not a tensor file this package wrote"):
        load_walker_policy(str(tmp_path / "bad.pt"))
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(WalkerCheckpointError, match="not a walker policy"):
        load_walker_policy(str(tmp_path / "other.pt"))


# ------------------------------------------------------------- evaluation
def _falling_policy(td):
    td.set("action", torch.tensor([-1.0, 1.0, -1.0, 1.0]).expand(*td.batch_size, 4).clone())
    return td


@pytest.mark.slow
def test_failure_rate_counts_a_fixed_number_of_episodes_per_env():
    res = evaluate_failure_rate(_falling_policy, 6, seed=0, num_envs=4, steps_per_batch=20)
    assert res["episodes"] == 6 and res["falls"] == 6 and res["failure_rate"] == 1.0 and res["success_rate"] == 0.0
    assert res["reached_end"] == 0 and res["timeouts"] == 0
    assert res["length_mean"] < 200 and res["return_mean"] < -90
    again = evaluate_failure_rate(_falling_policy, 6, seed=0, num_envs=4, steps_per_batch=20)
    assert {k: v for k, v in again.items() if k != "seconds"} == {k: v for k, v in res.items() if k != "seconds"}
    with pytest.raises(ValueError, match="episodes"):
        evaluate_failure_rate(_falling_policy, 0)


@pytest.mark.slow
def test_failure_rate_is_not_biased_toward_short_episodes():
    """Env 0 falls at once, env 1 (the oracle, noise-free) walks to the end: each counts its quota."""
    from torchrl_sail.envs.bipedal import load_walker_oracle

    oracle = load_walker_oracle()

    def policy(td):
        td = oracle(td)
        a = td.get("action").clone()
        a[0] = torch.tensor([-1.0, 1.0, -1.0, 1.0])
        td.set("action", a)
        return td

    res = evaluate_failure_rate(policy, 4, seed=0, num_envs=2, noise_std=0.0, steps_per_batch=100)
    # Counting the first 4 episodes to finish would give 4 falls; the quotas give 2 of 4.
    assert res["episodes"] == 4 and res["falls"] == 2 and res["reached_end"] == 2
    assert res["failure_rate"] == 0.5 and res["success_rate"] == 0.5


# ------------------------------------------------------------ shipped files
def test_shipped_demonstration_is_one_successful_noisy_traversal():
    from torchrl_sail.data import load_demonstrations

    raw = load_demonstrations(WALKER_DEMO_PATH)
    assert raw.ndim == 1 and raw.shape[0] > 500
    assert bool(raw["next", "terminated"][-1]) and not bool(raw["next", "done"][:-1].any())
    assert not bool(walker_fell(raw).any())
    demos = load_walker_demonstration()
    assert demos["observation"].shape == (raw.shape[0], 24) and demos["action"].abs().max() <= 1.0
    info = json.load(open(WALKER_DEMO_PATH + ".json"))
    assert info["steps"] == raw.shape[0] and info["tries"][-1]["outcome"] == REACHED_END


def test_missing_demonstration_is_a_named_error(tmp_path):
    from torchrl_sail.data import DemonstrationError

    with pytest.raises(DemonstrationError, match="make_walker_demo"):
        load_walker_demonstration(str(tmp_path / "nothing"))


@pytest.mark.parametrize("name", ["bc_policy.pt", "sail_policy.pt", "seed0/bc_policy.pt", "seed0/sail_policy.pt"])
def test_shipped_policies_load(name):
    path = os.path.join(WALKER_ASSETS, name)
    if not os.path.exists(path):
        pytest.fail(f"{path} is not shipped")
    actor, meta = load_walker_policy(path)
    assert sum(p.numel() for p in actor.parameters()) == 2904
    assert os.path.getsize(path) < 100_000


def test_default_sail_checkpoint_is_the_full_length_run():
    # mode=eval's default is the paper-length run (15000 iterations) from the seed-1 BC start; the README's
    # table and the command `mode=eval seed=1` depend on it
    _, sail = load_walker_policy(os.path.join(WALKER_ASSETS, "sail_policy.pt"))
    _, bc = load_walker_policy(os.path.join(WALKER_ASSETS, "bc_policy.pt"))
    assert sail["iteration"] == 15000 and sail["seed"] == bc["seed"] == 1


def test_oracle_is_small():
    assert os.path.getsize(WALKER_ORACLE_PATH) < 200_000


# -------------------------------------------------------------------- the app
def _run_app(tmp_path, *overrides):
    from torchrl_sail.app import compose_config, run_app

    cfg = compose_config(["domain=walker", "trainer.progress=false", "logger.backend=none", *overrides])
    return run_app(cfg, str(tmp_path))


@pytest.mark.slow
def test_app_eval_mode_writes_failure_rates_of_the_shipped_checkpoints(tmp_path):
    _run_app(tmp_path, "algo=sail", "mode=eval", "eval.episodes=1", "domain.eval_num_envs=1",
             "domain.eval_workers=1")
    res = json.load(open(tmp_path / "results.json"))
    assert res["domain"] == "walker" and res["mode"] == "eval" and set(res["policies"]) == {"bc", "sail", "oracle"}
    for name in ("bc", "sail", "oracle"):
        assert res[name] == res["policies"][name]
        assert res[name]["episodes"] == 1 and 0.0 <= res[name]["failure_rate"] <= 1.0
        assert os.path.samefile(res["checkpoints"][name], os.path.join(WALKER_ASSETS, os.path.basename(
            res["checkpoints"][name])))


def test_app_eval_mode_bad_checkpoint_is_a_named_error(tmp_path):
    from torchrl_sail.config import ConfigError

    with pytest.raises(WalkerCheckpointError, match="no walker policy"):
        _run_app(tmp_path, "mode=eval", "eval.episodes=1", f"domain.checkpoints.bc={tmp_path}/none.pt",
                 "domain.eval_policies=[bc]")
    with pytest.raises(ConfigError, match="domain.eval_policies: 'teacher' is not one of: bc, sail, oracle"):
        _run_app(tmp_path, "mode=eval", "domain.eval_policies=[bc,teacher]")


def h_files(run_dir):
    return sorted(os.listdir(run_dir / "policies"))


def _quick_failure_rate(policy, episodes, **kwargs):
    return {"failure_rate": 0.25, "success_rate": 0.5, "episodes": episodes, "falls": 1, "reached_end": 2,
            "timeouts": 1, "return_mean": 0.0, "length_mean": 1.0, "seconds": 0.0}


def test_app_trains_bc_and_sail_and_writes_fig3(tmp_path, monkeypatch):
    # the traversals are replaced (the tests above and the mode=eval test run real ones): this is about the run
    monkeypatch.setattr("torchrl_sail.domains.walker.evaluate_failure_rate", _quick_failure_rate)
    res = _run_app(tmp_path, "algo=sail", "trainer.iterations=3", "trainer.eval_interval=2",
                   "trainer.checkpoint_interval=0", "domain.bc_epochs=2", "algo.policy_start_episodes=0",
                   "eval.episodes=2", "domain.train_eval_episodes=2", "domain.num_envs=4", "domain.eval_num_envs=2",
                   "domain.eval_workers=1", "domain.collector=local", "domain.steps_per_batch=20")
    on_disk = json.load(open(tmp_path / "results.json"))
    assert on_disk["bc"]["episodes"] == 2 and on_disk["sail"]["episodes"] == 2
    assert [h["iteration"] for h in on_disk["history"]] == [0, 2, 3]
    assert all(0.0 <= h["failure_rate"] <= 1.0 and 0.0 <= h["success_rate"] <= 1.0 for h in on_disk["history"])
    assert h_files(tmp_path) == ["sail_policy_000000.pt", "sail_policy_000002.pt", "sail_policy_000003.pt"]
    assert os.path.getsize(tmp_path / "fig3.png") > 1000
    assert res["timings"]["iterations"] == 3 and res["timings"]["episodes"] >= 3
    bc, _ = load_walker_policy(str(tmp_path / "bc_policy.pt"))
    sail, meta = load_walker_policy(str(tmp_path / "sail_policy.pt"))
    assert meta["iteration"] == 3
    # SAIL moved the policy away from its BC start
    assert not torch.equal(gaussian_mlp(bc).net[0].weight, gaussian_mlp(sail).net[0].weight)
    # the run's snapshots are what best_snapshot reads: equal evaluations keep the earliest, a loadable policy
    from studies.best_snapshot import select_best_snapshot

    rec = select_best_snapshot(str(tmp_path))
    assert (rec["policy"], rec["iteration"], rec["evaluations"]) == ("sail", 0, 3)
    best, best_meta = load_walker_policy(str(tmp_path / "sail_best_policy.pt"))
    assert best_meta["iteration"] == 0
    assert torch.equal(gaussian_mlp(best).net[0].weight, gaussian_mlp(bc).net[0].weight)


def test_app_rejects_unknown_collector_and_algo(tmp_path):
    from torchrl_sail.config import ConfigError

    with pytest.raises(ConfigError, match="domain.collector='threads' is not one of: async, local"):
        _run_app(tmp_path, "algo=sail", "domain.collector=threads")
    with pytest.raises(ConfigError, match="not available on domain=walker"):
        _run_app(tmp_path, "algo=relent_irl")
    assert not os.listdir(tmp_path)  # refused before anything was written


def test_app_bc_only(tmp_path):
    _run_app(tmp_path, "algo=bc", "domain.bc_epochs=1", "eval.episodes=2", "domain.eval_num_envs=2",
             "domain.eval_workers=1")
    res = json.load(open(tmp_path / "results.json"))
    assert set(res["policies"]) == {"bc"} and res["bc"]["episodes"] == 2 and "sail" not in res
    assert os.path.getsize(tmp_path / "fig3.png") > 1000


def test_walker_action_spec_matches_the_env():
    from torchrl_sail.envs.bipedal import make_walker_env
    from torchrl_sail.domains.walker import WALKER_ACTION_SPEC

    assert WALKER_ACTION_SPEC == make_walker_env(1, noise_std=0.0, step_counter=False).action_spec
