"""The verification command ``python -m torchrl_sail.verify``, run as a subprocess."""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import pytest
import torch

from torchrl_sail.tabular import grad_log_stationary, random_mdp, td_fixed_point
from torchrl_sail.verify import VerifyInputError, load_mdp_file, main, verify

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
    cases["garbage"] = (garbage, "is not a tensor file this package wrote")
    random_bytes = os.path.join(tmp, "random.pt")
    with open(random_bytes, "wb") as fh:
        fh.write(random.Random(0).randbytes(1000))
    cases["random_bytes"] = (random_bytes, "is not a tensor file this package wrote (or it holds objects other "
                                           "than tensors); it was not loaded")
    pickled = os.path.join(tmp, "pickled.pt")
    torch.save({"transition": os.system}, pickled)
    cases["pickled_callable"] = (pickled, "is not a tensor file this package wrote")
    cases["no_such_path"] = (os.path.join(tmp, "does", "not", "exist.pt"), "no such file")
    return cases


# the cases the command is run for as a subprocess; every case also runs in-process through main()
SUBPROCESS_CASES = ["missing_logits", "logits_shape", "rows", "two_classes", "no_such_path", "garbage", "random_bytes"]


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    """Start the commands together (the bad ones spend their time importing), then collect."""
    tmp = str(tmp_path_factory.mktemp("verify"))
    good = os.path.join(tmp, "good.pt")
    torch.save(good_model(), good)
    out = os.path.join(tmp, "estimate.pt")
    cases = bad_files(tmp)
    procs = {"good": (popen(["--mdp", good, "--transitions", 100_000, "--out", out], tmp), None)}
    for name in SUBPROCESS_CASES:
        path, match = cases[name]
        procs[name] = (popen(["--mdp", path, "--transitions", 1000], tmp), match)
    results = {}
    try:
        for name, (proc, match) in procs.items():
            stdout, stderr = proc.communicate(timeout=300)
            results[name] = (proc.returncode, stdout, stderr, match)
    finally:
        for proc, _ in procs.values():  # only on a timeout: stop what this fixture started
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return {"results": results, "good": good, "out": out}


@pytest.mark.slow
def test_cli_success(cli_runs):
    rc, stdout, stderr, _ = cli_runs["results"]["good"]
    assert rc == 0, stderr
    record = json.loads(stdout.strip().splitlines()[-1])
    assert record["relative_error"] < 0.1, record
    assert record["transitions"] >= 100_000  # measured: relative error 0.05-0.07 at this budget
    assert record["states"] == S and record["actions"] == A and record["gamma"] == 1.0
    est = torch.load(cli_runs["out"], weights_only=True)
    assert est.dtype == torch.float32 and est.shape == (S, S * A)
    # the written estimate is the one the reported error was computed from
    mdp, logits, _ = load_mdp_file(cli_runs["good"])
    ref = grad_log_stationary(mdp, logits)
    err = float((est.double() - ref).norm() / ref.norm())
    assert abs(err - record["relative_error"]) < 1e-4


def check_error_output(rc, stdout, stderr, match):
    assert rc == 2, (rc, stdout, stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    assert match in lines[0], lines[0]
    assert "Traceback" not in stderr and "weights_only" not in stderr  # never the advice to unpickle it
    assert stdout.strip() == ""


@pytest.mark.parametrize("name", SUBPROCESS_CASES)
def test_cli_bad_input_subprocess(cli_runs, name):
    check_error_output(*cli_runs["results"][name])


BAD = [
    "missing_logits", "missing_transition", "logits_shape", "transition_shape", "rows", "nan_logits",
    "two_classes", "transient", "not_a_dict", "garbage", "random_bytes", "pickled_callable", "no_such_path",
]


@pytest.mark.parametrize("name", BAD)
def test_main_bad_input(tmp_path, capsys, name):
    path, match = bad_files(str(tmp_path))[name]
    rc = main(["--mdp", path, "--transitions", "1000"])
    out = capsys.readouterr()
    check_error_output(rc, out.out, out.err, match)


@pytest.mark.parametrize(
    "args,match",
    [(["--gamma", "1.5"], "--gamma must lie in [0, 1]"), (["--transitions", "0"], "--transitions must be positive")],
)
def test_main_bad_arguments(tmp_path, capsys, args, match):
    path = str(tmp_path / "good.pt")
    torch.save(good_model(), path)
    rc = main(["--mdp", path, *args])
    out = capsys.readouterr()
    check_error_output(rc, out.out, out.err, match)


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
    torch.save({k: v for k, v in model.items() if k != "logits"}, path)
    with pytest.raises(VerifyInputError, match="missing key 'logits'"):
        load_mdp_file(path)


def test_verify_an_episodic_mdp_on_its_restart_chain(tmp_path):
    """With terminal states, verify links restarts and compares with the restart chain's gradient."""
    mdp, logits = random_mdp(S, A, seed=2)
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    path = str(tmp_path / "episodic.pt")
    initial = torch.full((S,), 1.0 / (S - 1))
    initial[S - 1] = 0.0  # episodes do not start in the terminal state
    torch.save({"transition": mdp.dense_transition(), "initial": initial, "logits": logits,
                "terminal": terminal}, path)
    record = verify(path, transitions=100_000, seed=0)
    assert record["relative_error"] < 0.15, record  # measured 0.06-0.09 at 100k (0.32 without the restart link)
    loaded, _, _ = load_mdp_file(path)
    assert bool(loaded.terminal[S - 1]) and not bool(loaded.terminal[: S - 1].any())
    assert grad_log_stationary(loaded, logits)[S - 1].abs().max() == 0  # no gradient on a terminal state


def test_help_describes_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "relative_error" in text and "torch.save" in text
    for option in ("--mdp", "--gamma", "--transitions", "--seed", "--out", "--behavior-logits-key", "--no-weights",
                   "--weight-mode", "--truncation", "--beta", "--trace-clip"):
        entry = text.split(f"\n  {option}", 1)[1].split("\n  --", 1)[0]
        assert len(entry.split()) > 3, option  # the option and its text
