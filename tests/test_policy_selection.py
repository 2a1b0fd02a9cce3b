"""Reward-free policy selection: DemoStateDistance (how far a policy's states are from the demonstrated
ones), PolicySelectionHook (keep the policy of the evaluation with the lowest such number) and
trainer.select_by on a gym run."""
import math

import pytest
import torch
from test_gym_domain import gym_app

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.config import ConfigError, load_config
from torchrl_sail.data import DemoStateDistance
from torchrl_sail.domains.gym import load_gym_policy
from torchrl_sail.trainer import CheckpointError, EvaluationHook, PolicySelectionHook


# ------------------------------------------------------------------ the measure
def test_state_distance_by_hand():
    demos = torch.tensor([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])  # std of x: sqrt(8/3); y never varies
    sx = math.sqrt(8 / 3)
    states = torch.tensor([[0.0, 1.0], [4.0, 0.0]])
    out = DemoStateDistance(demos)(states)
    # coverage: demo 0 -> (0,1) at 1 (y in its own units), demo 1 -> either at 2/sx, demo 2 -> (4,0) at 0
    assert out["demo_coverage"] == pytest.approx((1.0 + 2 / sx + 0.0) / 3)
    # fidelity: (0,1) -> demo 0 at 1, (4,0) -> demo 2 at 0
    assert out["demo_fidelity"] == pytest.approx(0.5)
    assert out["state_distance"] == pytest.approx(out["demo_coverage"] + out["demo_fidelity"])


def test_state_distance_is_zero_on_the_demonstrations_and_grows_with_the_part_not_reached():
    g = torch.Generator().manual_seed(0)
    demos = torch.cumsum(torch.randn(200, 5, generator=g), 0)  # a trajectory
    measure = DemoStateDistance(demos)
    assert measure(demos)["state_distance"] == pytest.approx(0.0, abs=1e-6)
    reached = [measure(demos[:n])["demo_coverage"] for n in (200, 150, 100, 50)]
    assert reached[0] == pytest.approx(0.0, abs=1e-6) and all(a < b for a, b in zip(reached, reached[1:]))
    # a policy that never leaves the first demonstrated state: perfect fidelity, poor coverage
    still = measure(demos[:1].expand(300, 5).clone())
    assert still["demo_fidelity"] == pytest.approx(0.0, abs=1e-6) and still["demo_coverage"] > reached[-1]


def test_over_episodes_counts_an_early_end_in_full():
    g = torch.Generator().manual_seed(2)
    demos = torch.cumsum(torch.randn(100, 3, generator=g), 0)
    measure = DemoStateDistance(demos)
    full, fallen = demos.clone(), demos[:30].clone()
    # in the union the full episode covers what the fallen one missed; over episodes it does not
    assert measure(torch.cat([full, full, fallen]))["demo_coverage"] == pytest.approx(0.0, abs=1e-6)
    each = measure.over_episodes([full, full, fallen])
    assert each["demo_coverage"] == pytest.approx(measure(fallen)["demo_coverage"] / 3)
    assert each["state_distance"] == pytest.approx(each["demo_coverage"] + each["demo_fidelity"])
    with pytest.raises(ValueError, match="no episodes to measure"):
        measure.over_episodes([])


def test_state_distance_chunks_give_the_same_numbers():
    g = torch.Generator().manual_seed(1)
    demos, states = torch.randn(37, 3, generator=g), torch.randn(23, 3, generator=g)
    whole = DemoStateDistance(demos, chunk=10_000)(states)
    for chunk in (1, 5, 36):
        assert DemoStateDistance(demos, chunk=chunk)(states) == pytest.approx(whole, rel=1e-12)


def test_state_distance_rejects_bad_states():
    with pytest.raises(ValueError, match="demo_states is empty"):
        DemoStateDistance(torch.zeros(0, 3))
    with pytest.raises(ValueError, match=r"must be \[num_states, state_dim\], got shape \(3,\)"):
        DemoStateDistance(torch.zeros(3))
    with pytest.raises(TypeError, match="must be a float tensor"):
        DemoStateDistance(torch.zeros(4, 2, dtype=torch.long))
    measure = DemoStateDistance(torch.randn(4, 2))
    with pytest.raises(ValueError, match="states has 3 coordinates, the demonstrated states 2"):
        measure(torch.zeros(5, 3))
    with pytest.raises(ValueError, match="states holds NaN or infinite values"):
        measure(torch.tensor([[0.0, float("nan")]]))
    with pytest.raises(ValueError, match="states is empty"):
        measure(torch.zeros(0, 2))


# --------------------------------------------------------------------- the hook
class _State:
    def __init__(self):
        self.iteration = self.frames = self.episodes = 0


class _Trainer:
    """What the hooks read of a trainer: its counters."""

    def __init__(self):
        self.state = _State()


def _run(values, policy, key="state_distance"):
    """Drive an EvaluationHook + PolicySelectionHook over iterations 0..len(values)-1 (one evaluation each);
    the policy's weight is set to the iteration before each evaluation."""
    trainer = _Trainer()
    evaluation = EvaluationHook(lambda it: {key: values[it]}, interval=1)
    hook = PolicySelectionHook(evaluation, policy, key=key)
    with torch.no_grad():
        policy.weight.fill_(0.0)
    evaluation.on_train_start(trainer, {})
    hook.on_train_start(trainer, {})
    for it in range(1, len(values)):
        trainer.state.iteration, trainer.state.frames = it, 100 * it
        with torch.no_grad():
            policy.weight.fill_(float(it))
        evaluation.after_iteration(trainer, {})
        hook.after_iteration(trainer, {})
    evaluation.on_train_end(trainer)
    hook.on_train_end(trainer)
    return evaluation, hook


def test_selection_keeps_the_policy_of_the_lowest_evaluation():
    policy = torch.nn.Linear(1, 1, bias=False)
    _, hook = _run([3.0, 2.0, 0.5, 0.5, 4.0], policy)
    assert hook.selected == {"iteration": 2, "frames": 200, "episodes": 0, "state_distance": 0.5}  # a tie keeps the earlier
    chosen = hook.selected_policy()
    assert chosen is not policy and float(chosen.weight.detach()) == 2.0
    assert float(policy.weight.detach()) == 4.0  # the live policy is untouched


def test_selection_can_keep_the_start():
    policy = torch.nn.Linear(1, 1, bias=False)
    _, hook = _run([0.1, 2.0, 3.0], policy)
    assert hook.selected["iteration"] == 0 and float(hook.selected_policy().weight.detach()) == 0.0


def test_selection_state_round_trips_and_checks_its_key():
    policy = torch.nn.Linear(1, 1, bias=False)
    evaluation, hook = _run([3.0, 1.0, 2.0], policy)
    fresh = PolicySelectionHook(evaluation, torch.nn.Linear(1, 1, bias=False), key="state_distance")
    fresh.load_state_dict(hook.state_dict())
    assert fresh.selected == hook.selected and float(fresh.selected_policy().weight.detach()) == 1.0
    other = PolicySelectionHook(evaluation, policy, key="demo_coverage")
    with pytest.raises(CheckpointError, match="selection is by 'state_distance', this run's by 'demo_coverage'"):
        other.load_state_dict(hook.state_dict())


def test_selection_fails_loudly_on_a_missing_or_nan_number():
    policy = torch.nn.Linear(1, 1, bias=False)
    trainer = _Trainer()
    evaluation = EvaluationHook(lambda it: {"return_mean": 1.0}, interval=1)
    evaluation.on_train_start(trainer, {})
    with pytest.raises(KeyError, match="reports no such number \\(it reports: return_mean\\)"):
        PolicySelectionHook(evaluation, policy, key="state_distance").on_train_start(trainer, {})
    with pytest.raises(ValueError, match="at iteration 0 gave nan, not a finite number"):
        _run([float("nan")], policy)


# ------------------------------------------------------------ trainer.select_by
@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sail_reuse", "gail"])
def test_select_by_state_distance_saves_and_evaluates_the_selected_policy(algo, swingup_demos, tmp_path):
    res = gym_app(tmp_path, f"algo={algo}", f"demos.path={swingup_demos}", "trainer.iterations=4",
                  "trainer.eval_interval=1", "eval.episodes=2", "domain.bc_epochs=5",
                  "trainer.select_by=state_distance")
    name = "sail" if algo.startswith("sail") else algo
    history = res["history"]
    assert all({"state_distance", "demo_coverage", "demo_fidelity"} <= set(h) for h in history)
    best = min(history, key=lambda h: h["state_distance"])  # min keeps the first of equal values, as the hook
    sel = res["selection"]
    assert sel["by"] == "state_distance" and sel["policy"] == f"{name}_selected"
    assert sel["iteration"] == best["iteration"] and sel["state_distance"] == best["state_distance"]
    assert set(res["policies"]) == {"supervised", name, f"{name}_selected"}
    actor, meta = load_gym_policy(str(tmp_path / f"{name}_selected_policy.pt"), env_id="Pendulum-v1")
    assert meta["iteration"] == best["iteration"] and meta["selected_by"] == "state_distance"
    # the selected policy's final evaluation is that of the file
    if best["iteration"] == 0:  # the start: the BC policy itself
        bc, _ = load_gym_policy(str(tmp_path / "bc_policy.pt"))
        for a, b in zip(actor.parameters(), bc.parameters()):
            assert torch.equal(a, b)


def test_select_by_is_refused_where_nothing_reports_it(tmp_path):
    with pytest.raises(ConfigError, match="domain=racetrack's training evaluation does not report it"):
        run_app(compose_config(["domain=racetrack_quick", "algo=sail", "trainer.progress=false", "logger.backend=none",
                                "trainer.select_by=state_distance"]), str(tmp_path / "a"))
    with pytest.raises(ConfigError, match="trainer.select_by"):  # the reward is no choice
        load_config(compose_config(["domain=gym", "algo=sail_reuse", "trainer.select_by=return_mean"]))


def test_select_by_needs_training_evaluations(swingup_demos, tmp_path):
    with pytest.raises(ConfigError, match="needs trainer.eval_interval > 0, not 0"):
        gym_app(tmp_path, "algo=sail_reuse", f"demos.path={swingup_demos}", "trainer.eval_interval=0",
                "trainer.select_by=state_distance")


@pytest.mark.slow
def test_eval_episodes_sets_the_training_evaluations_episodes(swingup_demos, tmp_path):
    res = gym_app(tmp_path, "algo=sail_reuse", f"demos.path={swingup_demos}", "trainer.iterations=2",
                  "trainer.eval_interval=1", "eval.episodes=2", "domain.bc_epochs=5", "trainer.eval_episodes=3")
    assert [h["episodes_evaluated"] for h in res["history"]] == [3, 3, 3]
    assert res["policies"]["sail"]["episodes"] == 2  # the final evaluation keeps eval.episodes


def test_eval_episodes_is_refused_where_nothing_reads_it(tmp_path):
    with pytest.raises(ConfigError, match="domain=racetrack's training evaluation has its own episodes"):
        run_app(compose_config(["domain=racetrack_quick", "algo=sail", "trainer.progress=false", "logger.backend=none",
                                "trainer.eval_episodes=10"]), str(tmp_path / "a"))
