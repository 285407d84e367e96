"""Adaptation: the belief over the hidden mode, the trust-region machinery, COLA (Algorithm 2) and the baselines.

belief (Bayesian filter, eq. bf) and trpo (Fisher-vector products, CG, line search) < cola (eq. opa; exact and
fast paths) < baselines (COLA, MAML, Q-mix and the oracle as agents). Imports ``colalib.learn`` and below.
"""

from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent
from colalib.adapt.belief import BayesFilter, FixedBelief, SwitchingBayesFilter, VanillaBelief
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA

__all__ = ["BayesFilter", "COLAAgent", "COLAConfig", "ExactCOLA", "FastCOLA", "FixedBelief", "MAMLAgent",
           "OracleAgent", "QMixAgent", "SwitchingBayesFilter", "VanillaBelief"]
