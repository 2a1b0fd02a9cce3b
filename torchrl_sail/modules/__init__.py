"""Networks: policies SAIL trains, gradient networks ``f_w``, and the peers' critics and discriminators."""
from .grad_nets import TabularGradNet, find_tabular_grad_net, make_mlp_grad_net, make_tabular_grad_net
from .exploration import EpsilonUniformLogits, HeldGaussianExploration, epsilon_uniform_logits
from .critics import TabularValue, make_mlp_qvalue, make_mlp_value, make_tabular_value, spec_action_bounds
from .discriminators import (MLPDiscriminator, TabularDiscriminator, make_mlp_discriminator,
                             make_tabular_discriminator)
from .standardize import Standardize
from .policies import (GaussianMLP, TabularSoftmaxPolicy, find_tabular_policy, make_categorical_mlp_actor,
                       make_epsilon_uniform_actor, make_gaussian_actor, make_tabular_actor, with_learned_scale)

__all__ = [
    "EpsilonUniformLogits",
    "GaussianMLP",
    "find_tabular_policy",
    "MLPDiscriminator",
    "TabularDiscriminator",
    "TabularValue",
    "HeldGaussianExploration",
    "Standardize",
    "TabularGradNet",
    "TabularSoftmaxPolicy",
    "find_tabular_grad_net",
    "epsilon_uniform_logits",
    "make_categorical_mlp_actor",
    "make_epsilon_uniform_actor",
    "make_gaussian_actor",
    "make_mlp_discriminator",
    "make_mlp_grad_net",
    "make_mlp_qvalue",
    "spec_action_bounds",
    "make_mlp_value",
    "make_tabular_actor",
    "make_tabular_discriminator",
    "make_tabular_grad_net",
    "make_tabular_value",
    "with_learned_scale",
]
