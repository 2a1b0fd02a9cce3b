"""mode=eval on the racetrack: the shipped policies reproduce the comparison's figures; saved policies round-trip."""
import pytest
import torch

from test_app import QUICK, TINY, app
from torchrl_sail.domains.racetrack import (RacetrackPolicyError, build_racetrack, load_racetrack_policy,
                                            save_racetrack_policy)

QUIET = ["trainer.progress=false", "logger.backend=none"]


def test_shipped_policies_reproduce_the_comparison_table(tmp_path):
    """`sail domain=racetrack algo=sail mode=eval`: the exact returns of the README's racetrack comparison (the
    best seed of each method: SAIL seed 2, GAIL logit seed 1, DAgger seed 1) and of the supervised start."""
    res = app(tmp_path, "domain=racetrack", "algo=sail", "mode=eval", "eval.episodes=20", *QUIET)
    exact = {k: v["return_exact"] for k, v in res["policies"].items()}
    assert exact == pytest.approx({"supervised": 2.925584, "sail": 4.780631, "gail": 4.768359, "dagger": 4.794511,
                                   "optimal": 4.794593}, abs=2e-6)
    assert set(res["checkpoints"]) == {"sail", "gail", "dagger"}


def test_a_trained_policy_is_saved_and_mode_eval_gives_its_result_again(tmp_path):
    train = app(tmp_path / "train", *QUICK, "seed=2", *QUIET)
    path = tmp_path / "train" / "sail_policy.pt"
    assert path.exists()
    again = app(tmp_path / "eval", *TINY, "algo=sail", "mode=eval", "eval.episodes=50", "seed=2", "demos.episodes=10",
                f"domain.checkpoints.sail={path}", "domain.eval_policies=[supervised,sail]", *QUIET)
    for name in ("supervised", "sail"):
        assert again["policies"][name]["return_exact"] == pytest.approx(train["policies"][name]["return_exact"],
                                                                        abs=1e-9)
        # the same evaluation seed (seed + 10000): the Monte-Carlo episodes too
        assert again["policies"][name]["return_mean"] == train["policies"][name]["return_mean"]


def test_bad_policy_files_are_named(tmp_path):
    from omegaconf import OmegaConf

    small = OmegaConf.create({"track": {"width": 7, "height": 8, "off_x_max": 5, "inner_x": [2, 5], "max_steps": 60},
                              "oracle_gamma": 0.99})
    rt, _ = build_racetrack(small)
    probs = torch.full((rt.mdp.num_states, rt.num_actions), 1.0 / rt.num_actions)
    save_racetrack_policy(probs, str(tmp_path / "p.pt"), rt)
    loaded, _ = load_racetrack_policy(str(tmp_path / "p.pt"), rt)
    assert torch.equal(loaded, probs)
    with pytest.raises(RacetrackPolicyError, match="no racetrack policy at"):
        load_racetrack_policy(str(tmp_path / "missing.pt"), rt)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(RacetrackPolicyError, match="is not a racetrack policy file"):
        load_racetrack_policy(str(tmp_path / "other.pt"), rt)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(RacetrackPolicyError, match="junk.pt is not a tensor file this package wrote"):
        load_racetrack_policy(str(tmp_path / "junk.pt"), rt)
    small.track.max_steps = 80
    rt2, _ = build_racetrack(small)
    with pytest.raises(RacetrackPolicyError, match="another track .*max_steps"):
        load_racetrack_policy(str(tmp_path / "p.pt"), rt2)
    with pytest.raises(ValueError, match="a policy of shape"):
        save_racetrack_policy(probs[:3], str(tmp_path / "q.pt"), rt)
    with pytest.raises(RacetrackPolicyError, match="domain.checkpoints.gail is empty"):
        app(tmp_path / "e", *TINY, "algo=sail", "mode=eval", "domain.checkpoints.gail=", "domain.eval_policies=[gail]",
            *QUIET)
