"""Analytic policy gradients (APG) through the differentiable eager plant (docs/APG.md).

- :mod:`options`: the ``[apg]`` table of a training config, checked key by key;
- :mod:`network`: the policy and critic MLPs (batch-invariant affine layers) and their checkpoint files;
- :mod:`policy`: the trained policy as ``controller.kind = "apg"`` (residual on TDC, or direct);
- :mod:`rollout`: one episode of B ships through the engine's ClosedLoop, window by window, with its graph;
- :mod:`train`: short-horizon training with a learned terminal value (SHAC style) and its run folder;
- :mod:`gradients`: the norm of dCost/dtheta over the horizon.
"""
