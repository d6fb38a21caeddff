"""Actor-critic HDP learner of AC-TDC (paper Sect. 2.2-2.5, Table 2; D17-D29).

- :mod:`networks`: per-ship actor and critic modules (weights (B, in, out), z = x W).
- :mod:`rules`: the pluggable parts: which layers learn, the critic target, the step rules,
  weight renormalisation, the learning-rate schedule.
- :mod:`hdp`: the generic learner; gradients from torch autograd.
- :mod:`fast`: the exact closed-form path for the paper's rule (issue 7).
"""

from .hdp import HDPLearner, build_learner
from .networks import BatchedMLP, sigma

__all__ = ["BatchedMLP", "HDPLearner", "build_learner", "sigma"]
