"""The actor-critic HDP learner of AC-TDC (paper Sect. 2.2-2.5, Table 2; D17-D29).

- :mod:`networks`: per-ship actor and critic modules (weights (B, in, out), z = x W);
- :mod:`rules`: the pluggable parts, each a registry: which layers learn, the critic
  target, the step rules, weight renormalisation, the learning-rate schedule;
- :mod:`hdp`: the generic learner; gradients from torch autograd;
- :mod:`fast`: the exact closed-form path for the paper's rule;
- :mod:`implementations`: the registry of implementations and ``auto``'s choice.
"""

from . import fast as _fast  # noqa: F401  (registers "fast")
from .hdp import HDPLearner
from .implementations import LEARNERS, build_learner, choose_implementation, register_learner
from .networks import BatchedMLP, sigma
from .rules import CRITIC_TARGETS, LAYER_RULES, STEP_RULES, CriticTarget, LayerRule, StepRule

__all__ = ["BatchedMLP", "CRITIC_TARGETS", "CriticTarget", "HDPLearner", "LAYER_RULES", "LEARNERS", "LayerRule",
           "STEP_RULES", "StepRule", "build_learner", "choose_implementation", "register_learner", "sigma"]
