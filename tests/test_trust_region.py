"""ParameterTrustRegion bounds the policy's distance from its start, exactly, and only when it must."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.config import ConfigError
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.trainer import SAILStep
from torchrl_sail.updaters import ParameterTrustRegion, SequentialTabularTD, StateDistMean


def test_projection_lands_on_the_sphere_along_the_same_direction():
    gen = torch.Generator().manual_seed(0)
    a, b = torch.nn.Parameter(torch.randn(4, 3, generator=gen)), torch.nn.Parameter(torch.randn(5, generator=gen))
    start = [a.detach().clone(), b.detach().clone()]
    region = ParameterTrustRegion([a, b], radius=0.5)
    delta = [torch.randn(4, 3, generator=gen), torch.randn(5, generator=gen)]
    with torch.no_grad():
        a.add_(delta[0]), b.add_(delta[1])
    before = torch.cat([d.flatten() for d in delta]).norm()
    assert before > 0.5
    assert float(region.project_()) == pytest.approx(float(before), rel=1e-6)
    moved = torch.cat([(a - start[0]).flatten(), (b - start[1]).flatten()]).detach()
    assert float(moved.norm()) == pytest.approx(0.5, rel=1e-6)
    cos = torch.nn.functional.cosine_similarity(moved, torch.cat([d.flatten() for d in delta]), 0)
    assert float(cos) == pytest.approx(1.0, abs=1e-6)
    assert float(region.distance()) == pytest.approx(0.5, rel=1e-6)


def test_inside_the_ball_nothing_changes_bit_for_bit():
    w = torch.nn.Parameter(torch.randn(7, generator=torch.Generator().manual_seed(1)))
    region = ParameterTrustRegion([w], radius=1.0)
    with torch.no_grad():
        w.add_(0.1)
    before = w.detach().clone()
    region.project_()
    assert torch.equal(w.detach(), before)


def test_parameters_without_grad_are_not_bounded():
    w, frozen = torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(2), requires_grad=False)
    region = ParameterTrustRegion([w, frozen], radius=1.0)
    with torch.no_grad():
        frozen.add_(10.0)
    assert float(region.distance()) == 0.0
    region.project_()
    assert torch.equal(frozen.detach(), torch.full((2,), 10.0))


def test_state_dict_restores_the_centre_and_rejects_another_shape():
    w = torch.nn.Parameter(torch.zeros(3))
    region = ParameterTrustRegion([w], radius=2.0)
    state = region.state_dict()
    other_w = torch.nn.Parameter(torch.ones(3))
    other = ParameterTrustRegion([other_w], radius=9.0)
    other.load_state_dict(state)
    assert other.radius == 2.0 and float(other.distance()) == pytest.approx(3 ** 0.5)
    with pytest.raises(ValueError, match="saved centre does not match"):
        ParameterTrustRegion([torch.nn.Parameter(torch.zeros(4))], radius=1.0).load_state_dict(state)


@pytest.mark.parametrize("radius", [0.0, -1.0])
def test_a_radius_that_is_not_positive_is_an_error(radius):
    with pytest.raises(ValueError, match="radius must be > 0"):
        ParameterTrustRegion([torch.nn.Parameter(torch.zeros(1))], radius=radius)


def test_no_trainable_parameter_is_an_error():
    with pytest.raises(ValueError, match="no parameter with requires_grad"):
        ParameterTrustRegion([torch.zeros(2)], radius=1.0)


def _step(radius, lr=0.5):
    S, A = 4, 2
    actor = make_tabular_actor(S, A, torch.randn(S, A, generator=torch.Generator().manual_seed(2)))
    f = make_tabular_grad_net(S, S * A)
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=0.0)
    mu.update(TensorDict({"observation": torch.tensor([0, 1, 3])}, [3]))
    demos = TensorDict({"observation": torch.tensor([0, 1, 2]), "action": torch.tensor([1, 1, 0])}, [3])
    region = None if radius is None else ParameterTrustRegion(objective.parameters(), radius)
    step = SAILStep(SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1), objective,
                    torch.optim.SGD(objective.parameters(), lr=lr), demos, grad_net=f, trust_region=region)
    return step, objective, region


def _theta(objective):
    return torch.cat([p.detach().flatten() for p in objective.parameters()])


def test_sail_step_keeps_the_policy_within_the_radius_and_reports_the_drift():
    step, objective, region = _step(radius=0.3)
    start = _theta(objective)
    drifts = [float(step.policy_step()["policy_drift"]) for _ in range(30)]
    assert float((_theta(objective) - start).norm()) == pytest.approx(0.3, rel=1e-5)  # the likelihood pulls outwards
    assert drifts[0] < 0.3 < drifts[-1]  # the first step fits in the ball, later ones are projected back
    unbounded, objective_u, _ = _step(radius=None)
    for _ in range(30):
        assert "policy_drift" not in unbounded.policy_step()
    assert float((_theta(objective_u) - start).norm()) > 1.0


def test_a_radius_never_reached_leaves_the_trajectory_unchanged():
    bounded, objective_b, _ = _step(radius=1e6)
    free, objective_f, _ = _step(radius=None)
    for _ in range(10):
        bounded.policy_step(), free.policy_step()
    assert torch.equal(_theta(objective_b), _theta(objective_f))


def test_a_checkpoint_with_a_trust_region_restores_it_and_refuses_a_step_without_one():
    step, objective, region = _step(radius=0.3)
    for _ in range(5):
        step.policy_step()
    state = step.state_dict()
    again, objective2, region2 = _step(radius=0.3)
    again.load_state_dict(state)
    assert torch.equal(torch.cat([c.flatten() for c in region2.center]), torch.cat([c.flatten() for c in region.center]))
    free, _, _ = _step(radius=None)
    with pytest.raises(ValueError, match="written with a trust region"):
        free.load_state_dict(state)
    with pytest.raises(ValueError, match="written without a trust region"):
        again.load_state_dict(free.state_dict())


TRACK = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
         "domain.track.inner_x=[2,5]", "domain.track.max_steps=60", "eval.episodes=20", "trainer.progress=false",
         "demos.episodes=10", "logger.backend=none", "seed=1", "algo.policy_lr=0.5"]
TINY = [*TRACK, "trainer.iterations=6", "domain.num_envs=4", "algo.episodes_per_iteration=4",
        "trainer.eval_interval=3", "trainer.checkpoint_interval=3"]


@pytest.mark.slow
def test_the_app_bounds_the_policy_by_algo_trust_radius(tmp_path):
    run_app(compose_config([*TINY, "algo.trust_radius=0.05"]), str(tmp_path / "bounded"))
    step = torch.load(tmp_path / "bounded" / "checkpoint.pt", weights_only=False)["step"]
    center = torch.cat([c.flatten() for c in step["trust_region"]["center"]])
    params = step["objective"]
    theta = torch.cat([v.flatten() for k, v in params.items() if k.startswith("actor_network_params")
                       and "logits" in k])
    assert step["trust_region"]["radius"] == 0.05
    assert float((theta - center).norm()) == pytest.approx(0.05, rel=1e-4)  # reached the bound and held there


def test_trust_radius_with_split_half_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="trust_radius is not available with algo.split_half"):
        run_app(compose_config([*TRACK, "algo=sail_uniform", "algo.iterations=2", "algo.sample_episodes=4",
                                "algo.replay_episodes=2", "algo.trust_radius=0.1"]), str(tmp_path))


def test_on_the_walker_policy_the_region_bounds_exactly_the_stepped_weights():
    from torchrl_sail.domains.walker import make_walker_policy
    from torchrl_sail.modules import make_mlp_grad_net

    gen = torch.Generator().manual_seed(0)
    demos = TensorDict({"observation": torch.randn(20, 24, generator=gen),
                        "action": torch.rand(20, 4, generator=gen) * 2 - 1}, [20])
    actor = make_walker_policy(demonstrations=demos)
    f = make_mlp_grad_net(24, sum(p.numel() for p in actor.parameters() if p.requires_grad), (8,))
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
    region = ParameterTrustRegion(objective.parameters(), radius=1e-3)
    assert sum(p.numel() for p in region.params) == objective.num_params  # the fixed log-std is not bounded
    objective.state_dist_mean.update(demos[:5])
    opt = torch.optim.RMSprop(objective.parameters(), lr=1e-2)
    for _ in range(3):
        losses = objective(demos)
        opt.zero_grad()
        sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
        opt.step()
        region.project_()
    assert float(region.distance()) == pytest.approx(1e-3, rel=1e-4)
    with torch.no_grad():  # the actor itself (what the collector runs) moved with the objective's weights
        moved = torch.cat([p.flatten() for p in actor.parameters() if p.requires_grad])
        assert float((moved - torch.cat([c.flatten() for c in region.center])).norm()) == pytest.approx(1e-3, rel=1e-4)
