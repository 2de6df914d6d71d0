"""Networks: MLP actors shared by a team's agents and stacked critic ensembles."""

from zacl.networks.mlp import MLP, Actor, CriticEnsemble

__all__ = ["MLP", "Actor", "CriticEnsemble"]
