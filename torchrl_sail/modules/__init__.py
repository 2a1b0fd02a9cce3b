"""Networks: policies SAIL trains and gradient networks ``f_w``."""
from .grad_nets import TabularGradNet, find_tabular_grad_net, make_mlp_grad_net, make_tabular_grad_net
from .exploration import HeldGaussianExploration
from .standardize import Standardize
from .policies import GaussianMLP, TabularSoftmaxPolicy, make_categorical_mlp_actor, make_gaussian_actor, make_tabular_actor

__all__ = [
    "GaussianMLP",
    "HeldGaussianExploration",
    "Standardize",
    "TabularGradNet",
    "TabularSoftmaxPolicy",
    "find_tabular_grad_net",
    "make_categorical_mlp_actor",
    "make_gaussian_actor",
    "make_mlp_grad_net",
    "make_tabular_actor",
    "make_tabular_grad_net",
]
