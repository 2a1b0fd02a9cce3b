"""Property-based tests of the off-policy weights and the emphatic trace (``torchrl_sail.data.offpolicy``).

The rule under test is the module's own::

    F_0 = 1,   F_t = beta * min(c, rho_{t-1}) * F_{t-1} + (1 - beta)   [clipped at trace_clip]
    w_t = F_t * min(c, rho_t),   F = 1 at every episode start

Hypothesis draws random episodes (``N x T`` with ``T = 1`` included, ratios from 0 (``e^-10000``) to ``e^60``,
random done / truncated marks, ``beta``, ``c`` and ``trace_clip``) and every test compares against the rule
written out below as a plain loop over Python floats. The fixed-seed example tests stay in
``tests/test_offpolicy.py``.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from tensordict import TensorDict

from torchrl_sail.data import OffPolicyWeights, emphatic_trace
from torchrl_sail.data.offpolicy import _trace_by_segment

# No example database: a run does not replay failures stored by an earlier one, so each run draws afresh.
PROPERTY = settings(max_examples=60, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
RHO_CLAMP = 50.0  # OffPolicyWeights.ratios clamps log rho at 50 before exp (an overflow guard)


# --------------------------------------------------------------------------- the rule, written out

def reference_trace(r_trace, starts, beta, trace_clip, initial_trace=None, initial_ratio=None):
    """``F`` of rows of truncated ratios, one Python float at a time, as the module docstring states the rule."""
    out = []
    for n, (row, row_starts) in enumerate(zip(r_trace, starts)):
        F_prev = 1.0 if initial_trace is None else float(initial_trace[n])
        r_prev = 1.0 if initial_trace is None else float(initial_ratio[n])
        F_row = []
        for t, (r, start) in enumerate(zip(row, row_starts)):
            if t == 0 and initial_trace is None:
                f = 1.0  # F_0 = 1
            else:
                f = beta * r_prev * F_prev + (1.0 - beta)
                if trace_clip is not None:
                    f = min(f, trace_clip)
            if start:
                f = 1.0
            F_row.append(f)
            F_prev, r_prev = f, float(r)
        out.append(F_row)
    return out


def reference_rho(log_pi, log_mu):
    return math.exp(min(log_pi - log_mu, RHO_CLAMP))


def reference_weights(log_pi, log_mu, ends, *, c, beta, trace_clip, hold=None, step_count=None):
    """``(w, F, r)`` rows for rows of transitions: ``ends[n][t]`` marks ``("next", "done")`` or
    ``("next", "truncated")``, so the trace restarts at ``t + 1`` and at each row's first step."""
    r = [[min(c, reference_rho(lp, lm)) for lp, lm in zip(a, b)] for a, b in zip(log_pi, log_mu)]
    starts = [[True] + [bool(e) for e in row[:-1]] for row in ends]
    r_trace = r
    if hold is not None:
        r_trace = [[x if int(k) % hold == 0 else 1.0 for x, k in zip(row, ks)] for row, ks in zip(r, step_count)]
    F = reference_trace(r_trace, starts, beta, trace_clip)
    w = [[f * x for f, x in zip(fr, rr)] for fr, rr in zip(F, r)]
    return w, F, r


# --------------------------------------------------------------------------- strategies

LOG_RATIO = st.one_of(st.floats(-40.0, 40.0), st.sampled_from([-1e4, -745.0, -60.0, 0.0, 49.9, 50.0, 60.0]))
LOG_PROB = st.one_of(st.floats(-40.0, 20.0), st.sampled_from([-700.0, -60.0, 0.0, 55.0]))
TRUNCATION = st.one_of(st.floats(1e-3, 50.0), st.sampled_from([1.0, 10.0]))
TRACE_CLIP = st.one_of(st.none(), st.floats(1.0, 100.0), st.sampled_from([1.0, 1.5, 3.0]))  # small ones bind often
BETA_ANY = st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0]))  # emphatic_trace takes beta = 1 too
BETA = st.one_of(st.floats(0.0, 1.0, exclude_max=True), st.just(0.0))  # OffPolicyWeights: [0, 1)
DTYPES = st.sampled_from([torch.float64, torch.float32])


@st.composite
def shapes(draw, max_n=4, min_t=1, max_t=16):
    return draw(st.integers(1, max_n)), draw(st.integers(min_t, max_t))


@st.composite
def truncated_ratios(draw, shape):
    """``min(c, rho)`` as the transform makes it: tiny (down to exactly 0) to ``c``."""
    c = draw(TRUNCATION)
    log_ratio = draw(arrays(np.float64, shape, elements=LOG_RATIO))
    return np.minimum(c, np.exp(np.minimum(log_ratio, RHO_CLAMP))), c


class LogProbIsAction:
    """A stand-in target policy: ``log pi(a|s)`` is the action itself (summed over its last dimension when
    that has more than one entry), so a test sets each ``rho`` directly."""

    def get_dist(self, td):
        return self

    def log_prob(self, action):
        return action


@st.composite
def transitions(draw, shape=None, flat=False, max_t=16):
    """A batch of transitions with random behaviour / target log-probs, done and truncated marks and a
    step counter. ``flat``: batch ``[M]`` instead of ``[N, T]``."""
    N, T = shape if shape is not None else draw(shapes(max_t=max_t))
    k = draw(st.sampled_from([1, 2]))  # the action's last dimension: log pi is summed over it
    log_pi_parts = draw(arrays(np.float64, (N, T, k), elements=LOG_PROB))
    log_mu = draw(arrays(np.float64, (N, T), elements=LOG_PROB))
    done = draw(arrays(np.bool_, (N, T)))
    truncated = draw(arrays(np.bool_, (N, T)))
    step_count = draw(arrays(np.int64, (N, T), elements=st.integers(0, 50)))
    action = torch.from_numpy(log_pi_parts if k > 1 else log_pi_parts[..., 0])
    td = TensorDict({"action": action, "action_log_prob": torch.from_numpy(log_mu),
                     "step_count": torch.from_numpy(step_count)[..., None],
                     "next": {"done": torch.from_numpy(done)[..., None],
                              "truncated": torch.from_numpy(truncated)[..., None]}}, [N, T])
    rows = {"log_pi": log_pi_parts.sum(-1).tolist(), "log_mu": log_mu.tolist(),
            "ends": (done | truncated).tolist(), "step_count": step_count.tolist()}
    if flat:
        td = td.reshape(-1)
        rows = {key: [sum(v, [])] for key, v in rows.items()}
    return td, rows


def assert_rows_close(got: torch.Tensor, rows, rtol, atol=0.0):
    np.testing.assert_allclose(got.double().reshape(len(rows), -1).numpy(), np.array(rows, dtype=np.float64),
                               rtol=rtol, atol=atol)


# --------------------------------------------------------------------------- emphatic_trace

@PROPERTY
@given(data=st.data(), shape=shapes(), beta=BETA_ANY, trace_clip=TRACE_CLIP, carried=st.booleans())
def test_emphatic_trace_is_the_rule_bit_for_bit_in_float64(data, shape, beta, trace_clip, carried):
    """float64 ratios: the same float operations as the plain loop (the module promises it), so equal
    values, with and without a carried trace; F has ratio's shape and dtype."""
    ratio, _ = data.draw(truncated_ratios(shape))
    starts = data.draw(arrays(np.bool_, shape))
    init_F = init_r = None
    if carried:
        init_F = data.draw(arrays(np.float64, shape[0], elements=st.floats(0.0, 100.0)))
        init_r, _ = data.draw(truncated_ratios(shape[0]))
    F = emphatic_trace(torch.from_numpy(ratio), torch.from_numpy(starts), beta=beta, trace_clip=trace_clip,
                       initial_trace=None if init_F is None else torch.from_numpy(init_F),
                       initial_ratio=None if init_r is None else torch.from_numpy(init_r))
    assert F.shape == shape and F.dtype == torch.float64
    assert F.tolist() == reference_trace(ratio.tolist(), starts.tolist(), beta, trace_clip, init_F, init_r)


@PROPERTY
@given(data=st.data(), shape=shapes(), beta=BETA_ANY, trace_clip=TRACE_CLIP,
       starts_dtype=st.sampled_from([torch.bool, torch.int64, torch.float32]))
def test_emphatic_trace_in_float32_is_the_rule_within_rounding(data, shape, beta, trace_clip, starts_dtype):
    ratio, _ = data.draw(truncated_ratios(shape))
    starts = data.draw(arrays(np.bool_, shape))
    F = emphatic_trace(torch.from_numpy(ratio).float(), torch.from_numpy(starts).to(starts_dtype), beta=beta,
                       trace_clip=trace_clip)
    assert F.shape == shape and F.dtype == torch.float32
    # float32 ratios from float64 ones: relative rounding of ~1e-7 a step, at most 16 steps compounded
    assert_rows_close(F, reference_trace(ratio.tolist(), starts.tolist(), beta, trace_clip), rtol=1e-5, atol=1e-6)


@PROPERTY
@given(data=st.data(), shape=shapes(), beta=BETA_ANY, trace_clip=TRACE_CLIP, dtype=DTYPES, carried=st.booleans())
def test_emphatic_trace_bounds_and_restarts(data, shape, beta, trace_clip, dtype, carried):
    """1 - beta <= F (so F >= 0), F <= trace_clip when set, F == 1 at each restart and at column 0 when
    nothing is carried in."""
    ratio, _ = data.draw(truncated_ratios(shape))
    starts = torch.from_numpy(data.draw(arrays(np.bool_, shape)))
    kw = {}
    if carried:
        kw = {"initial_trace": torch.from_numpy(data.draw(arrays(np.float64, shape[0], elements=st.floats(0.0, 10.0)))),
              "initial_ratio": torch.from_numpy(data.draw(truncated_ratios(shape[0]))[0])}
        if trace_clip is not None:
            kw["initial_trace"] = kw["initial_trace"].clamp_max(trace_clip)
    F = emphatic_trace(torch.from_numpy(ratio).to(dtype), starts, beta=beta, trace_clip=trace_clip, **kw)
    assert torch.isfinite(F).all()
    assert (F >= 0).all()
    assert (F >= torch.tensor(1.0 - beta, dtype=dtype)).all()
    if trace_clip is not None:
        assert (F <= torch.tensor(trace_clip, dtype=dtype)).all()  # the clip as the tensor's dtype rounds it
    assert (F[starts] == 1).all()
    if not carried:
        assert (F[:, 0] == 1).all()


@PROPERTY
@given(data=st.data(), shape=shapes(), trace_clip=TRACE_CLIP, dtype=DTYPES)
def test_emphatic_trace_with_beta_zero_is_one(data, shape, trace_clip, dtype):
    ratio, _ = data.draw(truncated_ratios(shape))
    starts = torch.from_numpy(data.draw(arrays(np.bool_, shape)))
    F = emphatic_trace(torch.from_numpy(ratio).to(dtype), starts, beta=0.0, trace_clip=trace_clip)
    assert torch.equal(F, torch.ones(shape, dtype=dtype))


@PROPERTY
@given(data=st.data(), shape=shapes(), beta=BETA_ANY, trace_clip=TRACE_CLIP, dtype=DTYPES)
def test_emphatic_trace_is_monotone_in_every_ratio(data, shape, beta, trace_clip, dtype):
    """Raising any ratio never lowers any F (each step multiplies by non-negative numbers, adds and
    clips, all monotone also under rounding)."""
    ratio, c = data.draw(truncated_ratios(shape))
    bump = data.draw(arrays(np.float64, shape, elements=st.floats(0.0, 5.0)))
    starts = torch.from_numpy(data.draw(arrays(np.bool_, shape)))
    low = emphatic_trace(torch.from_numpy(ratio).to(dtype), starts, beta=beta, trace_clip=trace_clip)
    raised = np.minimum(c, ratio + bump)  # >= ratio, since ratio <= c; the cast to dtype keeps the order
    high = emphatic_trace(torch.from_numpy(raised).to(dtype), starts, beta=beta, trace_clip=trace_clip)
    assert (high >= low).all()


@PROPERTY
@given(data=st.data(), shape=shapes(min_t=2), beta=BETA_ANY, trace_clip=TRACE_CLIP, dtype=DTYPES)
def test_emphatic_trace_forgets_everything_before_a_restart(data, shape, beta, trace_clip, dtype):
    """From a restart at column s on, a row's F is the trace of its columns s: alone; the ratios before s
    (column s - 1's included) do not reach it."""
    N, T = shape
    ratio, _ = data.draw(truncated_ratios(shape))
    s = data.draw(st.integers(1, T - 1))
    starts = torch.from_numpy(data.draw(arrays(np.bool_, shape)))
    starts[:, s] = True
    ratio = torch.from_numpy(ratio).to(dtype)
    other = ratio.clone()
    other[:, :s] = torch.from_numpy(data.draw(truncated_ratios((N, s)))[0]).to(dtype)
    F = emphatic_trace(ratio, starts, beta=beta, trace_clip=trace_clip)
    assert torch.equal(F[:, s:], emphatic_trace(other, starts, beta=beta, trace_clip=trace_clip)[:, s:])
    assert torch.equal(F[:, s:], emphatic_trace(ratio[:, s:], starts[:, s:], beta=beta, trace_clip=trace_clip))


@PROPERTY
@given(data=st.data(), shape=shapes(max_t=24), beta=BETA_ANY, trace_clip=TRACE_CLIP, dtype=DTYPES)
def test_trace_by_segment_equals_emphatic_trace_exactly(data, shape, beta, trace_clip, dtype):
    """The flat-sample layout (segments side by side) promises the identical values."""
    ratio, _ = data.draw(truncated_ratios(shape))
    starts = data.draw(arrays(np.bool_, shape))
    starts[:, 0] = True  # its precondition
    ratio, starts = torch.from_numpy(ratio).to(dtype), torch.from_numpy(starts)
    got = _trace_by_segment(ratio, starts, beta=beta, trace_clip=trace_clip)
    assert got.shape == shape and got.dtype == dtype
    assert torch.equal(got, emphatic_trace(ratio, starts, beta=beta, trace_clip=trace_clip))


# --------------------------------------------------------------------------- OffPolicyWeights

@PROPERTY
@given(batch=transitions(), c=TRUNCATION, beta=BETA, trace_clip=TRACE_CLIP,
       hold=st.one_of(st.none(), st.integers(1, 5)))
def test_trace_weights_follow_the_rule(batch, c, beta, trace_clip, hold):
    """Mode ``trace`` on ``[N, T]`` batches: w = F * min(c, rho) with the trace restarting after every done or
    truncated mark (``hold``: one ratio per held block in the trace); shape and dtype of the batch's
    log-probs; no weight's ratio factor above c."""
    td, rows = batch
    weigher = OffPolicyWeights(LogProbIsAction(), truncation=c, beta=beta, trace_clip=trace_clip, hold=hold)
    w = weigher.weights(td)
    assert w.shape == td.shape and w.dtype == torch.float64
    ref_w, ref_F, _ = reference_weights(rows["log_pi"], rows["log_mu"], rows["ends"], c=c, beta=beta,
                                        trace_clip=trace_clip, hold=hold, step_count=rows["step_count"])
    assert_rows_close(w, ref_w, rtol=1e-9)
    F = torch.tensor(ref_F, dtype=torch.float64)
    assert (w >= 0).all() and (w <= c * F * (1 + 1e-12)).all()
    if trace_clip is not None:
        assert (w <= c * trace_clip * (1 + 1e-12)).all()
    assert torch.equal(weigher(td.clone())[weigher.out_key], w)  # the transform writes the same weights


@PROPERTY
@given(data=st.data(), c=TRUNCATION, beta=BETA, trace_clip=TRACE_CLIP, slice_len=st.integers(1, 6),
       use_slice_len=st.booleans())
def test_flat_samples_follow_the_rule_per_slice(data, c, beta, trace_clip, slice_len, use_slice_len):
    """A flat sample ``[M]``: with ``slice_len`` the rows are ``[-1, slice_len]`` slices, each restarting at
    its first step; without it one row whose episodes are cut at the done / truncated marks."""
    n_slices = data.draw(st.integers(1, 4))
    td, rows = data.draw(transitions(shape=(n_slices, slice_len)))
    flat = td.reshape(-1)
    if not use_slice_len:
        rows = {key: [sum(v, [])] for key, v in rows.items()}
    weigher = OffPolicyWeights(LogProbIsAction(), truncation=c, beta=beta, trace_clip=trace_clip,
                               slice_len=slice_len if use_slice_len else None)
    w = weigher.weights(flat)
    assert w.shape == flat.shape and w.dtype == torch.float64
    ref_w, _, _ = reference_weights(rows["log_pi"], rows["log_mu"], rows["ends"], c=c, beta=beta,
                                    trace_clip=trace_clip)
    assert_rows_close(w, ref_w, rtol=1e-9)


@PROPERTY
@given(batch=st.one_of(transitions(), transitions(flat=True)), c=TRUNCATION, beta=BETA, trace_clip=TRACE_CLIP)
def test_rho_mode_is_the_truncated_ratio(batch, c, beta, trace_clip):
    """Mode ``rho`` is min(c, rho) exactly (``ratios`` clamped at c), whatever beta and trace_clip; it
    reaches c exactly where rho >= c; rho is pi/mu (log rho clamped at 50)."""
    td, rows = batch
    weigher = OffPolicyWeights(LogProbIsAction(), mode="rho", truncation=c, beta=beta, trace_clip=trace_clip)
    w = weigher.weights(td)
    rho = weigher.ratios(td)
    assert w.shape == td.shape == rho.shape and w.dtype == torch.float64
    assert torch.equal(w, rho.clamp_max(c))
    assert (w <= c).all() and (w >= 0).all()
    ref_rho = [[reference_rho(lp, lm) for lp, lm in zip(a, b)] for a, b in zip(rows["log_pi"], rows["log_mu"])]
    assert_rows_close(rho, ref_rho, rtol=1e-12)
    assert (w[rho >= c] == c).all()


@PROPERTY
@given(batch=st.one_of(transitions(), transitions(flat=True)), c=TRUNCATION, trace_clip=TRACE_CLIP,
       hold=st.one_of(st.none(), st.integers(1, 5)))
def test_beta_zero_makes_the_trace_weights_the_rho_weights(batch, c, trace_clip, hold):
    td, _ = batch
    rho = OffPolicyWeights(LogProbIsAction(), mode="rho", truncation=c).weights(td)
    assert torch.equal(OffPolicyWeights(LogProbIsAction(), truncation=c, beta=0.0, trace_clip=trace_clip,
                                        hold=hold).weights(td), rho)


@PROPERTY
@given(batch=st.one_of(transitions(), transitions(flat=True)), c=TRUNCATION, beta=BETA, trace_clip=TRACE_CLIP)
def test_none_mode_is_all_ones(batch, c, beta, trace_clip):
    td, _ = batch
    w = OffPolicyWeights(LogProbIsAction(), mode="none", truncation=c, beta=beta, trace_clip=trace_clip).weights(td)
    assert torch.equal(w, torch.ones(td.shape))


@PROPERTY
@given(data=st.data(), shape=shapes(min_t=2, max_t=16), c=TRUNCATION, beta=BETA, trace_clip=TRACE_CLIP,
       hold=st.one_of(st.none(), st.integers(2, 5)), flat=st.booleans())
def test_carry_over_consecutive_calls_equals_one_call(data, shape, c, beta, trace_clip, hold, flat):
    """``carry=True``: a stream cut into 2 or 3 consecutive calls along time gives one call's weights on the
    whole, bit for bit (the carried trace goes through the same float operations), done / truncated marks
    at a cut included; ``reset_trace`` starts afresh."""
    N, T = shape
    if flat:
        N = 1
    td, _ = data.draw(transitions(shape=(N, T)))
    cuts = sorted(data.draw(st.sets(st.integers(1, T - 1), min_size=1, max_size=2)))
    if flat:
        td = td.reshape(-1)
    kw = {"truncation": c, "beta": beta, "trace_clip": trace_clip, "hold": hold}
    whole = OffPolicyWeights(LogProbIsAction(), **kw).weights(td)
    streamer = OffPolicyWeights(LogProbIsAction(), carry=True, **kw)
    bounds = [0, *cuts, T]
    parts = [streamer.weights(td[..., a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    assert torch.equal(torch.cat(parts, -1), whole)
    streamer.reset_trace()
    assert torch.equal(streamer.weights(td[..., :cuts[0]]), whole[..., :cuts[0]])


@PROPERTY
@given(data=st.data(), batch=st.one_of(transitions(), transitions(flat=True)), mode=st.sampled_from(["trace", "rho"]),
       nested=st.booleans())
def test_non_finite_behaviour_log_probs_are_refused(data, batch, mode, nested):
    """NaN / +-inf among the stored behaviour log-probs: a ValueError that names the key and counts them."""
    td, _ = batch
    n = td.numel()
    bad = data.draw(st.lists(st.tuples(st.integers(0, n - 1), st.sampled_from([math.nan, math.inf, -math.inf])),
                             min_size=1, max_size=4, unique_by=lambda x: x[0]))
    log_mu = td["action_log_prob"].reshape(-1).clone()
    for i, v in bad:
        log_mu[i] = v
    n_nan = sum(math.isnan(v) for _, v in bad)
    key = ("behaviour", "log_prob") if nested else "action_log_prob"
    td.set(key, log_mu.reshape(td.shape))
    name = repr(key)
    weigher = OffPolicyWeights(LogProbIsAction(), mode=mode, behavior_log_prob_key=key)
    with pytest.raises(ValueError, match=rf"OffPolicyWeights: {re.escape(name)} holds {n_nan} NaN and "
                                         rf"{len(bad) - n_nan} inf value"):
        weigher.weights(td)


@PROPERTY
@given(beta=st.one_of(st.floats(max_value=0.0, exclude_max=True), st.floats(min_value=1.0), st.just(math.nan)),
       c=st.one_of(st.floats(max_value=0.0), st.just(-math.inf)),
       trace_clip=st.floats(max_value=1.0, exclude_max=True))
def test_out_of_range_settings_are_refused(beta, c, trace_clip):
    with pytest.raises(ValueError, match="beta"):
        OffPolicyWeights(LogProbIsAction(), beta=beta)
    with pytest.raises(ValueError, match="truncation"):
        OffPolicyWeights(LogProbIsAction(), truncation=c)
    with pytest.raises(ValueError, match="trace_clip"):
        OffPolicyWeights(LogProbIsAction(), trace_clip=trace_clip)


@pytest.mark.parametrize("setting", ["truncation", "trace_clip"])
def test_nan_truncation_or_trace_clip_is_refused(setting):
    with pytest.raises(ValueError, match=f"{setting.replace('truncation', 'truncation c')}.*nan"):
        OffPolicyWeights(LogProbIsAction(), **{setting: math.nan})
