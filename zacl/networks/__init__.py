"""Networks: MLP actors shared by a team's agents and stacked critic ensembles, and their
entity-attention counterparts."""

from zacl.networks.attention import EntityActor, EntityCriticEnsemble
from zacl.networks.mlp import MLP, Actor, CriticEnsemble

__all__ = ["MLP", "Actor", "CriticEnsemble", "EntityActor", "EntityCriticEnsemble"]
