"""The racetrack domain of the paper (section 4.1) as an exact tabular MDP.

A car drives on a 33 x 9 grid (``x`` in ``0..32``, ``y`` in ``0..8``) with a
velocity ``(vx, vy)`` in ``{-2, ..., 2}^2``: 7425 grid states, plus one extra
absorbing terminal state (index 7425) that a completed lap leads into, so the
:class:`~torchrl_sail.tabular.TabularMDP` has 7426 states and 5 actions.

Rules (paper section 4.1; the first author's code fills the open points):

* Actions: ``0: vx+1``, ``1: vx-1``, ``2: vy+1``, ``3: vy-1``, ``4: keep``.
* One step: the position first moves by the *current* velocity, clipped to the
  grid (there are no walls, and clipping does not zero the velocity). Then the
  action changes the velocity, clipped to ``[-max_speed, max_speed]``, if it
  succeeds.
* ``keep`` always succeeds. Any other action fails with probability
  ``fail_prob_fast`` (0.8) when ``max(|vx|, |vy|) == max_speed`` and
  ``fail_prob_slow`` (0.1) otherwise; a failed action leaves the velocity as it
  was. The position move does not depend on success, so success and failure
  differ only in the new velocity (successor slots 0 and 1).
* Start: ``x=1, y=6``, velocity ``(0, 0)``, always.
* Off-track (the paper's bounds): ``x == 0``, ``y == 0``, ``x > 31``, ``y > 6``,
  and the inner rectangle ``2 < x < 31 and 2 < y < 6``. Every step that
  *lands* off-track scores ``off_track_penalty`` (-0.1). The author's code is
  off by one in ``x`` (``x >= 31`` and ``3 <= x < 30``); get it with
  ``RacetrackConfig(off_x_max=30, inner_x=(2, 30))``.
* Finish line: between rows ``y = 5`` and ``y = 6`` in the columns ``x < 3``.
  A step with old ``y <= 5``, new ``y >= 6`` and *landing* ``x < 3`` completes
  the lap: ``finish_reward`` (+5) and the episode ends (the successor is the
  terminal state, whatever the action's outcome; but see the off-track
  exception below). The reverse crossing (old
  ``y >= 6``, new ``y <= 5``, landing ``x < 3``) is the wrong way:
  ``wrong_way_penalty`` (-5) and the episode goes on. The finish columns are
  tested on the landing ``x`` only (the old ``x`` is not looked at).
* Where two rules apply to one step the reward is the **minimum** of the
  applicable rewards (as in the author's code): a wrong-way step that lands
  off-track scores -5, and a finishing crossing that lands off-track (only
  possible at ``x == 0``) scores -0.1. A step no rule applies to scores 0.
* **A finishing crossing that lands off-track does not end the episode** (by
  default): the lap is completed only by a crossing that scores
  ``finish_reward``. This is the author's code, where exactly the transitions
  whose (minimum) reward is +5 lead into the terminal state, and it is the only
  reading that reproduces the note's measured random-policy figures (about 5%
  finish within 500 steps, mean score about -53; with the crossing ending the
  episode a random policy finishes 60% of the time, mostly by sliding up the
  off-track column ``x = 0``). ``RacetrackConfig(off_track_finish_ends=True)``
  makes such a crossing end the episode as well (still scoring -0.1).

The score is the oracle's reward and the evaluation metric. The paper sets no
horizon; :attr:`RacetrackConfig.max_steps` (default 500) is the step limit
that :meth:`Racetrack.make_env` applies by truncation. Report it with every
result. It is not part of the MDP.

**The optimal policy takes a shortcut, it does not drive a lap.** At discount
0.99, with no action failing, it drives right to ``x = 3``, drops into the
infield at ``(3, 5)`` (two -0.1 steps there), goes back left into the finish
columns below the line and crosses the line upwards: 8 steps, score 4.8; its
exact expected score within 500 steps is 4.7946. (At discount 0.999 it goes to
``x = 5`` and cuts back diagonally with a single -0.1 step: 10 steps, score
4.9, expected 4.8976.) This is the faithful domain and the default here; a
variant forcing a full lap is not implemented.

State index: ``((x * height + y) * n_v + (vx + max_speed)) * n_v + (vy + max_speed)``
with ``n_v = 2 * max_speed + 1``; the terminal state is ``num_grid_states``.

Examples:
    >>> import torch
    >>> from torchrl_sail.envs import make_racetrack
    >>> track = make_racetrack()
    >>> track.mdp.num_states, track.mdp.num_actions, track.num_grid_states
    (7426, 5, 7425)
    >>> track.decode(torch.tensor(track.start_state))
    (tensor(1), tensor(6), tensor(0), tensor(0))
    >>> env = track.make_env(num_envs=4, seed=0)
    >>> env.rollout(3)["next", "observation"].shape
    torch.Size([4, 3])
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torchrl.envs import StepCounter, TransformedEnv

from ..tabular import TabularEnv, TabularMDP, value_iteration

__all__ = [
    "ACTION_NAMES",
    "ACTION_DELTAS",
    "RacetrackConfig",
    "Racetrack",
    "make_racetrack",
    "optimal_policy",
]

#: Names of the 5 actions, by index.
ACTION_NAMES = ("vx+1", "vx-1", "vy+1", "vy-1", "keep")
#: ``[5, 2]`` velocity change ``(dvx, dvy)`` of each action when it succeeds.
ACTION_DELTAS = torch.tensor([[1, 0], [-1, 0], [0, 1], [0, -1], [0, 0]], dtype=torch.int64)
_KEEP = 4


@dataclass(frozen=True)
class RacetrackConfig:
    """Parameters of the racetrack; the defaults are the paper's domain.

    Examples:
        >>> from torchrl_sail.envs import RacetrackConfig, make_racetrack
        >>> authors_bounds = RacetrackConfig(off_x_max=30, inner_x=(2, 30))
        >>> make_racetrack(authors_bounds).mdp.num_states
        7426

    Args:
        width, height: grid size; positions are ``0..width-1`` x ``0..height-1``.
        max_speed: velocities lie in ``[-max_speed, max_speed]``.
        fail_prob_fast: failure probability of a non-keep action when
            ``max(|vx|, |vy|) == max_speed``.
        fail_prob_slow: failure probability of a non-keep action otherwise.
        start: the start position ``(x, y)``; the start velocity is ``(0, 0)``.
        off_x_min, off_y_min: ``x <= off_x_min`` or ``y <= off_y_min`` is off-track.
        off_x_max, off_y_max: ``x > off_x_max`` or ``y > off_y_max`` is off-track.
        inner_x, inner_y: exclusive bounds of the off-track inner rectangle
            ``inner_x[0] < x < inner_x[1] and inner_y[0] < y < inner_y[1]``.
        off_track_penalty: reward of a step that lands off-track.
        finish_reward: reward of completing the lap (the episode then ends).
        wrong_way_penalty: reward of crossing the finish line the wrong way.
        finish_x_max: the finish columns are ``x < finish_x_max`` (landing x).
        finish_y: the finish line lies between rows ``finish_y`` and ``finish_y + 1``.
        off_track_finish_ends: whether a finishing crossing that lands off-track
            (scored ``min(finish_reward, off_track_penalty)``) ends the episode;
            ``False`` (the author's code) lets the episode go on.
        max_steps: step limit (truncation) of :meth:`Racetrack.make_env`;
            not part of the MDP.

    When several rewards apply to one step, the reward is their minimum.
    """

    width: int = 33
    height: int = 9
    max_speed: int = 2
    fail_prob_fast: float = 0.8
    fail_prob_slow: float = 0.1
    start: tuple[int, int] = (1, 6)
    off_x_min: int = 0
    off_y_min: int = 0
    off_x_max: int = 31
    off_y_max: int = 6
    inner_x: tuple[int, int] = (2, 31)
    inner_y: tuple[int, int] = (2, 6)
    off_track_penalty: float = -0.1
    finish_reward: float = 5.0
    wrong_way_penalty: float = -5.0
    finish_x_max: int = 3
    finish_y: int = 5
    off_track_finish_ends: bool = False
    max_steps: int = 500

    def __post_init__(self):
        if self.width < 1 or self.height < 1:
            raise ValueError(f"RacetrackConfig: width and height must be >= 1, got {self.width} x {self.height}")
        if self.max_speed < 1:
            raise ValueError(f"RacetrackConfig: max_speed must be >= 1, got {self.max_speed}")
        for name in ("fail_prob_fast", "fail_prob_slow"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"RacetrackConfig: {name} must lie in [0, 1], got {p}")
        sx, sy = self.start
        if not (0 <= sx < self.width and 0 <= sy < self.height):
            raise ValueError(
                f"RacetrackConfig: start {self.start} lies outside the {self.width} x {self.height} grid"
            )
        if self.max_steps < 1:
            raise ValueError(f"RacetrackConfig: max_steps must be >= 1, got {self.max_steps}")

    @property
    def num_velocities(self) -> int:
        """Number of values per velocity component, ``2 * max_speed + 1``."""
        return 2 * self.max_speed + 1

    @property
    def num_grid_states(self) -> int:
        """``width * height * num_velocities ** 2`` (7425 by default)."""
        return self.width * self.height * self.num_velocities**2


class Racetrack:
    """The racetrack: its config, its exact :class:`TabularMDP` and helpers.

    Build it with :func:`make_racetrack`. Attributes: ``config``, ``mdp``
    (``K = 2`` successor slots: 0 = the action succeeds, 1 = it fails; where
    both lead to the same state, or for ``keep``, slot 0 holds probability 1
    and slot 1 probability 0), ``num_grid_states``, ``terminal_state``
    (``== num_grid_states``, absorbing) and ``start_state``.

    Examples:
        >>> from torchrl_sail.envs import make_racetrack
        >>> track = make_racetrack()
        >>> track.start_state, track.terminal_state
        (387, 7425)
        >>> [int(v) for v in track.decode(track.start_state)]
        [1, 6, 0, 0]
    """

    def __init__(self, config: RacetrackConfig, mdp: TabularMDP):
        self.config = config
        self.mdp = mdp
        self.num_grid_states = config.num_grid_states
        self.terminal_state = self.num_grid_states
        self.start_state = int(self.encode(torch.tensor(config.start[0]), torch.tensor(config.start[1]),
                                           torch.tensor(0), torch.tensor(0)))

    @property
    def num_actions(self) -> int:
        return len(ACTION_NAMES)

    # ----------------------------------------------------------- encoding
    def encode(self, x, y, vx, vy) -> torch.Tensor:
        """State index of ``(x, y, vx, vy)``, elementwise over broadcast tensors."""
        return _encode(self.config, *(torch.as_tensor(t, dtype=torch.int64) for t in (x, y, vx, vy)))

    def decode(self, index) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(x, y, vx, vy)`` of grid state indices (elementwise).

        Raises ``ValueError`` for an index outside ``[0, num_grid_states)``: the
        terminal state has no position.
        """
        index = torch.as_tensor(index, dtype=torch.int64)
        if index.numel() and (index.min() < 0 or index.max() >= self.num_grid_states):
            raise ValueError(
                f"Racetrack.decode: indices must lie in [0, {self.num_grid_states}) "
                f"(index {self.terminal_state} is the terminal state), got "
                f"[{int(index.min())}, {int(index.max())}]"
            )
        return _decode(self.config, index)

    def off_track(self, x, y) -> torch.Tensor:
        """Bool mask: position ``(x, y)`` is off-track (elementwise)."""
        return _off_track(self.config, torch.as_tensor(x), torch.as_tensor(y))

    def track_ascii(self) -> str:
        """The grid as text, top row ``y = height - 1`` first: ``#`` off-track,
        ``.`` on track, ``S`` the start, ``F`` on-track finish cells (just below the line)."""
        cfg = self.config
        xs = torch.arange(cfg.width)
        rows = []
        for y in range(cfg.height - 1, -1, -1):
            off = self.off_track(xs, torch.full_like(xs, y))
            chars = ["#" if o else "." for o in off.tolist()]
            if y == cfg.finish_y:
                chars = [("F" if c == "." and x < cfg.finish_x_max else c) for x, c in enumerate(chars)]
            if y == cfg.start[1]:
                chars[cfg.start[0]] = "S"
            rows.append("".join(chars))
        return "\n".join(rows)

    # ---------------------------------------------------------------- env
    def make_env(self, num_envs: int = 1, seed: int | None = None, *, max_steps: int | None = None) -> TransformedEnv:
        """A batched TorchRL env: :class:`TabularEnv` plus a
        :class:`~torchrl.envs.StepCounter` truncating at ``max_steps``
        (default ``config.max_steps``)."""
        limit = self.config.max_steps if max_steps is None else int(max_steps)
        if limit < 1:
            raise ValueError(f"Racetrack.make_env: max_steps must be >= 1, got {limit}")
        return TransformedEnv(TabularEnv(self.mdp, num_envs, seed=seed), StepCounter(max_steps=limit))

    def __repr__(self) -> str:
        return (f"Racetrack(states={self.mdp.num_states}, actions={self.num_actions}, "
                f"start_state={self.start_state}, config={self.config})")


# ------------------------------------------------------------------ helpers
def _encode(cfg: RacetrackConfig, x, y, vx, vy) -> torch.Tensor:
    nv, m = cfg.num_velocities, cfg.max_speed
    return ((x * cfg.height + y) * nv + (vx + m)) * nv + (vy + m)


def _decode(cfg: RacetrackConfig, index: torch.Tensor):
    nv, m = cfg.num_velocities, cfg.max_speed
    vy = index % nv - m
    rest = index // nv
    vx = rest % nv - m
    pos = rest // nv
    return pos // cfg.height, pos % cfg.height, vx, vy


def _off_track(cfg: RacetrackConfig, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    inner = (cfg.inner_x[0] < x) & (x < cfg.inner_x[1]) & (cfg.inner_y[0] < y) & (y < cfg.inner_y[1])
    return (x <= cfg.off_x_min) | (y <= cfg.off_y_min) | (x > cfg.off_x_max) | (y > cfg.off_y_max) | inner


def _step_reward(cfg: RacetrackConfig, y, nx, ny, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Reward (minimum of the applicable rules, 0 if none) and the mask of moves that end the episode."""
    in_cols = nx < cfg.finish_x_max
    finish = in_cols & (y <= cfg.finish_y) & (ny > cfg.finish_y)
    wrong = in_cols & (y > cfg.finish_y) & (ny <= cfg.finish_y)
    off = _off_track(cfg, nx, ny)
    inf = torch.full(y.shape, float("inf"), dtype=dtype)
    r = inf
    for mask, value in ((off, cfg.off_track_penalty), (finish, cfg.finish_reward), (wrong, cfg.wrong_way_penalty)):
        r = torch.where(mask, torch.minimum(r, torch.tensor(value, dtype=dtype)), r)
    ends = finish if cfg.off_track_finish_ends else finish & ~off
    return torch.where(torch.isinf(r), torch.zeros((), dtype=dtype), r), ends


def make_racetrack(config: RacetrackConfig | None = None, *, dtype: torch.dtype = torch.float64) -> Racetrack:
    """Build the racetrack's exact :class:`TabularMDP` (vectorised, a few ms).

    Args:
        config: the domain's parameters; ``None`` is the paper's domain.
        dtype: float dtype of ``probs``, ``rewards`` and ``initial``.
    """
    cfg = config if config is not None else RacetrackConfig()
    G = cfg.num_grid_states
    S, A, m = G + 1, len(ACTION_NAMES), cfg.max_speed
    T = G  # the absorbing terminal state

    x, y, vx, vy = _decode(cfg, torch.arange(G))
    # 1) move by the current velocity, clipped to the grid (velocity kept)
    nx = (x + vx).clamp(0, cfg.width - 1)
    ny = (y + vy).clamp(0, cfg.height - 1)
    reward, ends = _step_reward(cfg, y, nx, ny, dtype)  # [G]
    # 2) the action changes the velocity if it succeeds
    svx = (vx[:, None] + ACTION_DELTAS[None, :, 0]).clamp(-m, m)  # [G, A]
    svy = (vy[:, None] + ACTION_DELTAS[None, :, 1]).clamp(-m, m)
    succ_ok = _encode(cfg, nx[:, None], ny[:, None], svx, svy)
    succ_fail = _encode(cfg, nx, ny, vx, vy)[:, None].expand(G, A)
    fast = torch.maximum(vx.abs(), vy.abs()) == m
    p_fail = torch.where(fast, cfg.fail_prob_fast, cfg.fail_prob_slow).to(dtype)[:, None].expand(G, A).clone()
    p_fail[:, _KEEP] = 0.0
    p_fail[succ_ok == succ_fail] = 0.0  # e.g. vx+1 at vx = max_speed: both outcomes agree
    succ = torch.stack([succ_ok, succ_fail], -1)  # [G, A, 2]
    probs = torch.stack([1.0 - p_fail, p_fail], -1)
    # a completed lap goes to the terminal state whatever the outcome
    succ[ends] = T
    probs[ends] = torch.tensor([1.0, 0.0], dtype=dtype)
    succ[probs[..., 1] == 0, 1] = succ[probs[..., 1] == 0, 0]

    successors = torch.cat([succ, torch.full((1, A, 2), T, dtype=torch.int64)], 0)
    probs = torch.cat([probs, torch.tensor([1.0, 0.0], dtype=dtype).expand(1, A, 2)], 0)
    rewards = torch.cat([reward[:, None, None].expand(G, A, 2), torch.zeros(1, A, 2, dtype=dtype)], 0)
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[T] = True
    initial = torch.zeros(S, dtype=dtype)
    start = int(_encode(cfg, torch.tensor(cfg.start[0]), torch.tensor(cfg.start[1]), torch.tensor(0), torch.tensor(0)))
    initial[start] = 1.0
    mdp = TabularMDP(successors.contiguous(), probs.contiguous(), rewards.contiguous(), initial, terminal)
    return Racetrack(cfg, mdp)


def optimal_policy(racetrack: Racetrack, gamma: float = 0.99) -> tuple[torch.Tensor, torch.Tensor]:
    """The oracle: deterministic argmax policy of value iteration on the exact model.

    Returns ``(actions [S] int64, Q [S, A] float64)``; ties go to the lowest
    action index, and the terminal state gets action 0 (it is never acted in).

    With the default config the policy does not drive a lap but takes the
    shortcut through the infield (right to ``x = 3``, two -0.1 steps at
    ``(3, 5)``, left, up across the finish line: 8 steps and score 4.8 when
    no action fails), with an exact expected score of about 4.795 within 500
    steps::

        >>> import torch
        >>> from torchrl_sail.envs import make_racetrack, optimal_policy
        >>> from torchrl_sail.tabular import finite_horizon_return
        >>> track = make_racetrack()
        >>> actions, Q = optimal_policy(track)
        >>> probs = torch.nn.functional.one_hot(actions, 5).double()
        >>> round(finite_horizon_return(track.mdp, probs, 500), 3)
        4.795
    """
    _, Q = value_iteration(racetrack.mdp, gamma)
    return Q.argmax(-1), Q
