"""The ensemble controls "BC x5" and "DAgger x5": BC and DAgger whose learner is the ensemble
of EnsembleDAgger and ThriftyDAgger, five networks acting as one (algorithms.base.
LearnerParams), without any gate. EnsembleDAgger - "DAgger x5" is then what the doubt and
discrepancy rules add beyond averaging five networks, which lowers the variance of the
policy's output, and so an l2 whose floor is label noise, by itself (the report's ensemble
row). Unbagged, as EnsembleDAgger's members (``algo.bootstrap=true`` bags them, as
ThriftyDAgger's); the members of one seed's initial ensemble are the same for all four.
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import EmptyParams
from sdagger_cli.algorithms.bc import BehaviourCloning
from sdagger_cli.algorithms.dagger import Dagger, DaggerParams
from sdagger_cli.config.ranges import ranged

CONTROL_MEMBERS = 5
"""K of the controls: EnsembleDAgger's and ThriftyDAgger's default."""


@dataclass
class BcEnsembleParams(EmptyParams):
    members: int = ranged(CONTROL_MEMBERS, 2, 64)
    """K, in [2, 64]."""


@dataclass
class DaggerEnsembleParams(DaggerParams):
    members: int = ranged(CONTROL_MEMBERS, 2, 64)
    """K, in [2, 64]."""


@register("bc_x5", title="BC ×5", rank=90, cite="control: BC with five networks")
class BcEnsemble(BehaviourCloning):
    Params = BcEnsembleParams
    control_of = "bc"


@register("dagger_x5", title="DAgger ×5", rank=95, cite="control: DAgger with five networks")
class DaggerEnsemble(Dagger):
    Params = DaggerEnsembleParams
    control_of = "dagger"
