"""The Gymnasium vector env's control step in the fused kernel (``fused_env_step``, docs/KERNEL_ABI.md).

:class:`FusedEnvStep` steps the B ships of :class:`acship.rl.core.ShipBatch`, each at its own step of
its own episode, in one C++ call per control step; :func:`env_kernel_supported` says where it computes
what the eager engine's :class:`~acship.engine.step.ClosedLoop` computes for the batch.  The backend is
chosen by :func:`acship.engine.backend.choose_env_backend`.
"""

from __future__ import annotations

import ctypes

import numpy as np
import torch

from ..fused.abi import ENV_POINTERS, FLOAT_PARAMS, INT_PARAMS
from ..fused.actuation import actuator_state, actuator_values, kernel_actuator, set_actuator_state
from .fused_backend import _check_abi, actuator_of, kernel_frame

#: the env options the kernel's step knows, in the order of its codes (abi.py env_mode, env_action_frame)
ENV_MODES = ("residual", "direct")
ENV_ACTION_FRAMES = ("inertial", "body")
ENV_KERNELS = {"float64": "fused_env_step", "float32": "fused_env_step_f32"}


def env_kernel_supported(cfg, opts) -> tuple[bool, str]:
    """(True, "") when :class:`FusedEnvStep` computes what the vector env's eager step computes for
    ``cfg`` and the env options ``opts``; else (False, why).  Static: it does not build the kernel."""
    if cfg.vessel.kind != "cybership2":
        return False, f"vessel.kind = {cfg.vessel.kind!r} runs on the eager engine (the kernel models CyberShip II)"
    if cfg.device != "cpu":
        return False, f"device must be 'cpu', got {cfg.device!r}"
    if cfg.randomise.kind != "none":
        return False, (f"randomise.kind = {cfg.randomise.kind!r} gives every ship its own plant parameters; "
                       "the kernel has one ship model for the batch")
    if cfg.dtype not in ENV_KERNELS:
        return False, f"dtype must be one of {tuple(ENV_KERNELS)}, got {cfg.dtype!r}"
    code, why = kernel_frame(cfg)
    if code is None:
        return False, why
    if opts.mode not in ENV_MODES:
        return False, f"rl.env.mode must be one of {ENV_MODES}, got {opts.mode!r}"
    if opts.action_frame not in ENV_ACTION_FRAMES:
        return False, f"rl.env.action_frame must be one of {ENV_ACTION_FRAMES}, got {opts.action_frame!r}"
    kind, params = actuator_of(cfg)
    ok, why = kernel_actuator(kind, params)
    if not ok:
        return False, why
    sea = getattr(cfg, "sea", None)
    if sea is not None and getattr(sea, "kind", "paper") != "paper":
        return False, f"sea.kind {sea.kind!r}: the vector env's kernel step has the paper's disturbance only"
    return True, ""


class FusedEnvStep:
    """One control step of the vector env's B ships in the kernel (``fused_env_step``; csrc/fused.cpp
    ``env_step``): the action map, D16, the held disturbance at each ship's own step, RK4, the
    divergence test and TDC at the new state, for :class:`acship.rl.core.ShipBatch`.

    The per-ship state stays in the batch's tensors; each :meth:`step` reads them and returns fresh
    ones (nothing the caller holds is overwritten)."""

    def __init__(self, lib, batch):
        _check_abi(lib)
        cfg, opts, B = batch.cfg, batch.opts, batch.B
        self.lib, self.B = lib, B
        self.dtype = batch.dtype
        self._fn = getattr(lib, ENV_KERNELS[cfg.dtype])
        self._fn.restype = ctypes.c_int
        self._keep = [x.contiguous() for x in (batch.eta_d, batch.eta_d_dot, batch.eta_d_ddot)]
        noise = batch.noise                                # (T, B, 3), written in place at each reset
        if not noise.is_contiguous():
            raise ValueError("FusedEnvStep: the batch's noise must be contiguous")
        self._noise = noise
        self._det = torch.as_tensor(np.asarray(batch.dist.det_mask, dtype=np.uint8))
        c, params, tdc = cfg.controller, batch.params, batch.tdc
        self.actuator = batch.actuator                     # None: ideal; else the model keeps its state
        act_ints, act_floats = actuator_values(*actuator_of(cfg))
        codes = {"B": B, "T": batch.T, "substeps": cfg.sim.substeps,
                 "velocity": {"difference": 0, "measured": 1}[c.velocity],
                 "tde": {"own": 0, "applied": 1}[opts.tde_recursion],
                 "frame": kernel_frame(cfg)[0],
                 "env_mode": ENV_MODES.index(opts.mode), "env_action_frame": ENV_ACTION_FRAMES.index(opts.action_frame),
                 "g_tilde_stride_k": noise.stride(0), "g_tilde_stride_b": noise.stride(1), **act_ints}
        self._ip = np.array([codes.get(n, 0) for n in INT_PARAMS], dtype=np.int64)
        fvals = {"h": batch.h, "position_bound": cfg.sim.position_bound, "velocity_bound": cfg.sim.velocity_bound,
                 "mbar": tdc.mbar.double().cpu().numpy(), "kp": tdc.kp.double().cpu().numpy(),
                 "kd": tdc.kd.double().cpu().numpy(), "gain": batch.gain.double().cpu().numpy(),
                 "M": params.M.double().numpy().ravel(), "Minv": params.Minv.double().numpy().ravel(),
                 "damping": params.damping.double().numpy().ravel(), "action_scale": opts.action_scale,
                 "deterministic_scale": batch.dist.det_scale, "action_scale_direct": opts.action_scale_direct,
                 **act_floats}
        self._dp = np.concatenate([np.asarray(fvals.get(n, np.zeros(size)), dtype=np.float64).reshape(size)
                                   for n, size in FLOAT_PARAMS])
        self._fixed = {"eta_d": self._keep[0], "eta_d_dot": self._keep[1], "eta_d_ddot": self._keep[2],
                       "g_tilde": noise, "det_mask": self._det}

    def step(self, batch, a: torch.Tensor):
        """(eta, nu, eta_1, eta_2, u_prev, U, u_tdc, e, e_dot, a, bad) after one control step of every
        ship of ``batch`` with actions a: (B, 3); each (B, 3) in the batch's dtype, bad (B,) bool."""
        B, dt = self.B, self.dtype
        out = torch.empty((10, B, 3), dtype=dt)
        bad = torch.empty(B, dtype=torch.bool)
        tdc = batch.tdc
        inputs = {"k": batch.k.contiguous(), "action": a.to(dt).contiguous(), "eta": batch.eta.contiguous(),
                  "nu": batch.nu.contiguous(), "eta_1": tdc.eta_1.contiguous(), "eta_2": tdc.eta_2.contiguous(),
                  "u_prev": tdc.u_prev.contiguous(), "u_tdc": batch.u_tdc.contiguous()}
        views = out.unbind(0)
        outs = dict(zip(("eta_out", "nu_out", "eta_1_out", "eta_2_out", "u_prev_out", "U_out", "u_tdc_out", "e_out",
                         "e_dot_out", "action_out"), views))
        outs["bad_out"] = bad
        if self.actuator is not None:
            inputs["act_state"] = actuator_state(self.actuator).to(dt)
            outs["act_state_out"] = torch.empty((B, 6), dtype=dt)
        tensors = {**self._fixed, **inputs, **outs}
        ptrs = (ctypes.c_void_p * len(ENV_POINTERS))(*[tensors[n].data_ptr() if n in tensors else None
                                                       for n in ENV_POINTERS])
        rc = self._fn(self._ip.ctypes.data, self._dp.ctypes.data, ptrs)
        if rc != 0:
            raise RuntimeError(f"{ENV_KERNELS[batch.cfg.dtype]} returned {rc} (bad sizes)")
        if self.actuator is not None:
            set_actuator_state(self.actuator, outs["act_state_out"])
        return (*views, bad)


__all__ = ["FusedEnvStep", "env_kernel_supported"]
