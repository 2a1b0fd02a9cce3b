"""The verification command ``python -m torchrl_sail.verify``, run as a subprocess."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from torchrl_sail.tabular import grad_log_stationary, random_mdp, td_fixed_point
from torchrl_sail.verify import VerifyInputError, load_mdp_file, verify

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
S, A = 6, 2


def command(*args):
    return [sys.executable, "-m", "torchrl_sail.verify", *map(str, args)]


def popen(args, cwd):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(command(*args), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def good_model(seed=3):
    mdp, logits = random_mdp(S, A, seed=seed)
    return {"transition": mdp.dense_transition(), "initial": mdp.initial, "logits": logits}


def bad_files(tmp):
    """name -> (path, expected fragment of the error message)."""
    good = good_model()
    cases = {}

    def save(name, obj, match):
        path = os.path.join(tmp, f"{name}.pt")
        torch.save(obj, path)
        cases[name] = (path, match)

    save("missing_logits", {k: v for k, v in good.items() if k != "logits"}, "missing key 'logits'")
    save("missing_transition", {k: v for k, v in good.items() if k != "transition"}, "missing key 'transition'")
    save("logits_shape", {**good, "logits": torch.zeros(S, A + 1)}, f"'logits' must have shape [S, A] = [{S}, {A}]")
    save("transition_shape", {**good, "transition": torch.ones(S, A) / A}, "'transition' must have shape [S, A, S]")
    rows = good["transition"].clone()
    rows[2, 1] *= 0.5
    save("rows", {**good, "transition": rows}, "rows must sum to 1")
    nan = good["logits"].clone()
    nan[0, 0] = float("nan")
    save("nan_logits", {**good, "logits": nan}, "finite")
    P = torch.zeros(4, 2, 4)
    P[0, :, 1] = P[1, :, 0] = P[2, :, 3] = P[3, :, 2] = 1.0
    save("two_classes", {"transition": P, "initial": torch.full((4,), 0.25), "logits": torch.zeros(4, 2)}, "closed classes")
    P = torch.zeros(3, 2, 3)
    P[0, 0, 1] = P[0, 1, 0] = P[1, 0, 0] = P[1, 1, 1] = 1.0
    P[2, :, 0] = 1.0
    save("transient", {"transition": P, "initial": torch.tensor([0.0, 0.0, 1.0]), "logits": torch.zeros(3, 2)}, "zero stationary probability")
    save("not_a_dict", [good["transition"]], "must hold a dict")
    garbage = os.path.join(tmp, "garbage.pt")
    with open(garbage, "w") as fh:
        fh.write("not a torch file\n")
    cases["garbage"] = (garbage, "cannot read")
    cases["no_such_path"] = (os.path.join(tmp, "does", "not", "exist.pt"), "no such file")
    return cases


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    """Start every command at once (they spend most of their time importing), then collect."""
    tmp = str(tmp_path_factory.mktemp("verify"))
    good = os.path.join(tmp, "good.pt")
    torch.save(good_model(), good)
    out = os.path.join(tmp, "estimate.pt")
    procs = {"good": (popen(["--mdp", good, "--transitions", 300_000, "--out", out], tmp), None)}
    for name, (path, match) in bad_files(tmp).items():
        procs[name] = (popen(["--mdp", path, "--transitions", 1000], tmp), match)
    procs["bad_gamma"] = (popen(["--mdp", good, "--gamma", 1.5], tmp), "--gamma must lie in [0, 1]")
    procs["bad_transitions"] = (popen(["--mdp", good, "--transitions", 0], tmp), "--transitions must be positive")
    results = {}
    for name, (proc, match) in procs.items():
        stdout, stderr = proc.communicate(timeout=120)
        results[name] = (proc.returncode, stdout, stderr, match)
    return {"results": results, "good": good, "out": out}


def test_cli_success(cli_runs):
    rc, stdout, stderr, _ = cli_runs["results"]["good"]
    assert rc == 0, stderr
    record = json.loads(stdout.strip().splitlines()[-1])
    assert record["relative_error"] < 0.1, record
    assert record["transitions"] >= 300_000
    assert record["states"] == S and record["actions"] == A and record["gamma"] == 1.0
    est = torch.load(cli_runs["out"], weights_only=True)
    assert est.dtype == torch.float32 and est.shape == (S, S * A)
    # the written estimate is the one the reported error was computed from
    model = good_model()
    mdp, logits, _ = load_mdp_file(cli_runs["good"])
    ref = grad_log_stationary(mdp, model["logits"])
    err = float((est.double() - ref).norm() / ref.norm())
    assert abs(err - record["relative_error"]) < 1e-4


BAD = [
    "missing_logits", "missing_transition", "logits_shape", "transition_shape", "rows", "nan_logits",
    "two_classes", "transient", "not_a_dict", "garbage", "no_such_path", "bad_gamma", "bad_transitions",
]


@pytest.mark.parametrize("name", BAD)
def test_cli_bad_input(cli_runs, name):
    rc, stdout, stderr, match = cli_runs["results"][name]
    assert rc == 2, (rc, stdout, stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    assert match in lines[0], lines[0]
    assert "Traceback" not in stderr
    assert stdout.strip() == ""


def test_verify_discounted_in_process(tmp_path):
    """gamma < 1 is checked against the update's own fixed point."""
    path = str(tmp_path / "mdp.pt")
    model = good_model(seed=5)
    torch.save(model, path)
    out = str(tmp_path / "est.pt")
    record = verify(path, gamma=0.9, transitions=200_000, seed=1, out=out)
    assert record["gamma"] == 0.9 and record["transitions"] >= 200_000
    assert record["relative_error"] < 0.1, record
    mdp, logits, _ = load_mdp_file(path)
    ref = td_fixed_point(mdp, logits, 0.9)
    est = torch.load(out, weights_only=True)
    assert abs(float((est.double() - ref).norm() / ref.norm()) - record["relative_error"]) < 1e-4
    with pytest.raises(VerifyInputError, match="missing key 'logits'"):
        torch.save({k: v for k, v in model.items() if k != "logits"}, path)
        load_mdp_file(path)
