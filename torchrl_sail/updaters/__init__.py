"""What changes state in SAIL: the TD update rules of ``f_w`` and the estimate of ``mu``.

The losses in :mod:`torchrl_sail.objectives` are pure; these objects apply them
(or an equivalent in-place rule) and hold the state that changes: optimiser
state, learning-rate schedules, the running mean ``mu``. Each has
``state_dict`` / ``load_state_dict``.
"""
from .divergence import TDDivergenceError
from .flat_mlp_td import FlatMLPTD, flat_mlp_support, make_minibatch_td
from .minibatch_td import MinibatchTD
from .mlp_semi_gradient import FusedTDLoss
from .state_dist_mean import StateDistMean
from .tabular_td import SequentialTabularTD
from .demo_support import DemoStateSupport
from .trust_region import ParameterTrustRegion

__all__ = ["DemoStateSupport", "FlatMLPTD", "FusedTDLoss", "flat_mlp_support", "make_minibatch_td", "MinibatchTD", "ParameterTrustRegion", "SequentialTabularTD", "StateDistMean", "TDDivergenceError"]
