"""Run metrics (D31) and their aggregation over ships.

Per ship and axis, over the samples t_0..t_T and over those with
t_k >= t_after: RMSE, max |e|, IAE (trapezoidal rule); control effort
h sum_k ||U_k||^2 and total variation sum_k ||U_k - U_(k-1)||_2.  Across
ships: mean, standard deviation and a 95% Student-t interval.

Where an actuator model runs (docs/ACTUATORS.md), :class:`ActuationAccumulator` adds per ship
``saturation_{all,after}``, the share of the control steps k (all of 0..T-1, and those with
t_k >= t_after) at which the actuators cut the demand, and ``tv_applied_{all,after}``, the total
variation sum_k ||U_app,k - U_app,k-1||_2 of the applied inertial input U_app = R(psi) tau_applied
(the same windows as ``tv``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

AXES = ("x", "y", "psi")


@functools.lru_cache(maxsize=256)
def t_quantile(p: float, dof: int) -> float:
    """Student-t quantile, computed here (:func:`_t_quantile_no_scipy`): exact to rounding for
    dof <= 200, below 1e-9 beyond; tests/test_metrics.py checks it against scipy.stats.t.ppf.
    Not scipy itself: importing scipy.stats costs 1-3 s of start-up in every process that
    summarises a run (a sweep worker, reproduce), and an installed acship must not need it."""
    return _t_quantile_no_scipy(p, dof)


def _t_cdf_central(x: float, dof: int) -> float:
    """P(|T| < x) for integer dof, the closed form of Abramowitz and Stegun 26.7.3 / 26.7.4:
    with theta = atan(x / sqrt(dof)), odd dof: (2 / pi) (theta + sin(theta) sum of the odd-ratio
    terms of cos(theta)); even dof: sin(theta) sum of the even-ratio terms."""
    th = math.atan(x / math.sqrt(dof))
    c2 = math.cos(th) ** 2
    if dof % 2 == 1:
        if dof == 1:
            return 2.0 * th / math.pi
        term = total = math.cos(th)
        for j in range(3, dof - 1, 2):          # 1 + 2/3 c^2 + (2 4)/(3 5) c^4 + ...
            term *= c2 * (j - 1) / j
            total += term
        return 2.0 / math.pi * (th + math.sin(th) * total)
    term = total = 1.0
    for j in range(2, dof - 1, 2):              # 1 + 1/2 c^2 + (1 3)/(2 4) c^4 + ...
        term *= c2 * (j - 1) / j
        total += term
    return math.sin(th) * total


def _t_quantile_no_scipy(p: float, dof: int) -> float:
    """Exact for dof <= 200 (bisection on the closed-form CDF); beyond, the Cornish-Fisher
    expansion in 1/dof, whose error there is below 1e-9."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"t_quantile: p must be in (0, 1), got {p}")
    if p < 0.5:
        return -_t_quantile_no_scipy(1.0 - p, dof)
    if p == 0.5:
        return 0.0
    if dof <= 200:
        target = 2.0 * p - 1.0                  # P(|T| < x) = 2 p - 1
        lo, hi = 0.0, 1.0
        while _t_cdf_central(hi, dof) < target:
            hi *= 2.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if _t_cdf_central(mid, dof) < target:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-15 * hi:
                break
        return 0.5 * (lo + hi)
    z = _norm_ppf(p)
    g1 = (z ** 3 + z) / 4
    g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96
    g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384
    g4 = (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / 92160
    n = dof
    return z + g1 / n + g2 / n ** 2 + g3 / n ** 3 + g4 / n ** 4


def _norm_ppf(p: float) -> float:
    from statistics import NormalDist

    return NormalDist().inv_cdf(p)


def summarize(values, level: float = 0.95) -> dict:
    """mean, std (ddof 1), 95% t interval, n of the finite values."""
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return {"mean": float("nan"), "std": float("nan"), "ci_low": float("nan"),
                "ci_high": float("nan"), "n": 0}
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "std": float("nan"), "ci_low": float("nan"), "ci_high": float("nan"), "n": 1}
    std = float(x.std(ddof=1))
    half = t_quantile(0.5 + level / 2, n - 1) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half, "n": n}


class MetricsAccumulator:
    """Streams D31 over a run on the run's device (no per-step host sync).

    ``add_state(k, e)`` for k = 0..T with e: (B, 3) (yaw wrapped);
    ``add_input(k, U)`` for k = 0..T-1.
    """

    def __init__(self, steps: int, h: float, t_after: float, batch: int, dtype, device):
        self.T, self.h = steps, h
        self.k_after = int(math.ceil(t_after / h - 1e-9))
        z = lambda *s: torch.zeros(*s, dtype=dtype, device=device)  # noqa: E731
        self.sq, self.iae, self.mx = z(2, batch, 3), z(2, batch, 3), z(2, batch, 3)
        self.n = [0, 0]
        self.effort, self.tv = z(2, batch), z(2, batch)
        self.u_prev = None

    def _windows(self, k):
        return (0, 1) if k >= self.k_after else (0,)

    def add_state(self, k: int, e: torch.Tensor) -> None:
        """Sample k = 0..T of the tracking error e: (B, 3), yaw wrapped (D15)."""
        e = e.detach()  # metrics are read, never differentiated: a run with gains that require grad keeps them out
        a = e.abs()
        e2 = squared_error(e)
        for w in self._windows(k):
            self.sq[w] += e2
            first = k == (0 if w == 0 else self.k_after)
            # trapezoid weights: h/2 at each end of the window, h inside, 0 for a one-sample window
            weight = (0.0 if first else 0.5 * self.h) if k == self.T else (0.5 * self.h if first else self.h)
            self.iae[w] += a * weight
            torch.maximum(self.mx[w], a, out=self.mx[w])
            self.n[w] += 1

    def add_input(self, k: int, U: torch.Tensor) -> None:
        """The input U: (B, 3) applied over step k = 0..T-1."""
        U = U.detach()  # metrics are read, never differentiated
        de = effort_increment(U, self.h)
        for w in self._windows(k):
            self.effort[w] += de
            if self.u_prev is not None and (w == 0 or k > self.k_after):
                self.tv[w] += (U - self.u_prev).norm(dim=-1)
        self.u_prev = U

    def result(self, diverged: np.ndarray) -> dict:
        """Per-ship metrics as numpy arrays; diverged ships get NaN."""
        host = lambda v: v.detach().cpu().numpy()  # noqa: E731
        return per_ship_metrics(host(self.sq), host(self.iae), host(self.mx), host(self.effort), host(self.tv),
                                self.n, diverged)


class ActuationAccumulator:
    """Streams the actuation metrics of the module docstring on the run's device (no per-step host sync).

    ``add(k, U_applied, saturated)`` for k = 0..T-1 with U_applied: (B, 3), saturated: (B,) bool."""

    def __init__(self, steps: int, h: float, t_after: float, batch: int, dtype, device):
        self.k_after = int(math.ceil(t_after / h - 1e-9))
        self.T = steps
        self.sat = torch.zeros(2, batch, dtype=dtype, device=device)
        self.tv = torch.zeros(2, batch, dtype=dtype, device=device)
        self.n = [0, 0]
        self.u_prev = None

    def add(self, k: int, U_applied: torch.Tensor, saturated: torch.Tensor) -> None:
        """Step k's applied input and saturation flag."""
        U = U_applied.detach()
        s = saturated.to(self.sat.dtype)
        for w in ((0, 1) if k >= self.k_after else (0,)):
            self.sat[w] += s
            self.n[w] += 1
            if self.u_prev is not None and (w == 0 or k > self.k_after):
                self.tv[w] += (U - self.u_prev).norm(dim=-1)
        self.u_prev = U

    def result(self, diverged: np.ndarray) -> dict:
        """{'saturation_all', 'saturation_after', 'tv_applied_all', 'tv_applied_after'}: (B,) float64 each,
        NaN for a diverged ship (and for a window without samples)."""
        sat, tv = self.sat.detach().cpu().double().numpy(), self.tv.detach().cpu().double().numpy()
        out = {}
        for w, tag in ((0, "all"), (1, "after")):
            share = sat[w] / self.n[w] if self.n[w] else np.full_like(sat[w], np.nan)
            tvw = tv[w].copy() if self.n[w] else np.full_like(tv[w], np.nan)
            share[diverged], tvw[diverged] = np.nan, np.nan
            out[f"saturation_{tag}"], out[f"tv_applied_{tag}"] = share, tvw
        return out


def squared_error(e: torch.Tensor) -> torch.Tensor:
    """e^2 per axis, the RMSE sum's increment (D31): e: (B, 3) -> (B, 3)."""
    return e * e


def effort_increment(U: torch.Tensor, h: float) -> torch.Tensor:
    """h ||U||^2, the control effort's increment over one step (D31): U: (B, 3) -> (B,)."""
    return h * (U * U).sum(-1)


def rmse_from_sums(sq, n):
    """sqrt(sum e^2 / n) (D31), for torch tensors and numpy arrays alike (n: an int or per ship)."""
    return (sq / n).sqrt() if isinstance(sq, torch.Tensor) else np.sqrt(sq / n)


def per_ship_metrics(sq, iae, mx, effort, tv, n, diverged: np.ndarray) -> dict:
    """The per-ship D31 metrics from the streamed sums of both windows (``all``, ``after``), in the
    run's dtype, then float64: sq, iae, mx: (2, B, 3) numpy; effort, tv: (2, B); n: the samples
    in each window; diverged ships (``diverged``: (B,) bool) get NaN.  Both backends of the engine
    (the eager :class:`MetricsAccumulator` and the kernel's sums) end here."""
    out = {}
    for w, tag in ((0, "all"), (1, "after")):
        vals = {"rmse": rmse_from_sums(sq[w], max(n[w], 1)), "iae": iae[w], "max_abs": mx[w]}
        for name, v in vals.items():
            v = np.asarray(v).astype(np.float64)
            if n[w] == 0:
                v = np.full_like(v, np.nan)
            for i, ax in enumerate(AXES):
                col = v[:, i].copy()
                col[diverged] = np.nan
                out[f"{name}_{ax}_{tag}"] = col
        for name, v in (("effort", effort[w]), ("tv", tv[w])):
            col = np.asarray(v).astype(np.float64)
            col[diverged] = np.nan
            out[f"{name}_{tag}"] = col
    return out


_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 has only trapz


def metrics_from_arrays(t, e, U, h: float, t_after: float) -> dict:
    """Independent numpy recomputation of D31 from recorded arrays.

    t: (T+1,), e: (T+1, B, 3) yaw-wrapped errors, U: (T, B, 3).  Used by
    reports and tests to check the streamed values.
    """
    out = {}
    mask_after = t >= t_after - 1e-9 * h
    for tag, m in (("all", np.ones_like(t, dtype=bool)), ("after", mask_after)):
        em = e[m]
        if em.shape[0] == 0:  # t_after beyond the run: no samples (as MetricsAccumulator: NaN)
            nan = np.full(e.shape[1], np.nan)
            out.update({f"{n}_{ax}_{tag}": nan.copy() for n in ("rmse", "max_abs", "iae") for ax in AXES})
            out[f"effort_{tag}"], out[f"tv_{tag}"] = np.zeros(e.shape[1]), np.zeros(e.shape[1])
            continue
        out.update({f"rmse_{ax}_{tag}": np.sqrt(np.mean(em[..., i] ** 2, 0)) for i, ax in enumerate(AXES)})
        out.update({f"max_abs_{ax}_{tag}": np.max(np.abs(em[..., i]), 0) for i, ax in enumerate(AXES)})
        out.update({f"iae_{ax}_{tag}": _trapezoid(np.abs(em[..., i]), dx=h, axis=0)
                    for i, ax in enumerate(AXES)})
        um = U[m[:-1]]
        out[f"effort_{tag}"] = h * np.sum(um ** 2, axis=(0, 2))
        out[f"tv_{tag}"] = np.sum(np.linalg.norm(np.diff(um, axis=0), axis=-1), axis=0)
    return out


def aggregate(per_ship: dict) -> dict:
    """{metric: summary over ships} of the per-ship (B,) metrics (D31)."""
    return {k: summarize(v) for k, v in per_ship.items()}
