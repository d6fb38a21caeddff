"""Per-step arrays of a run, kept on the device until the run ends."""

from __future__ import annotations

import numpy as np
import torch


class Recorder:
    """Preallocated (T+1 | T, B, ...) device buffers, every ``every``-th sample kept."""

    def __init__(self, steps, batch, every, dtype, device, step_fields: dict, state_fields: dict):
        self.every = every
        self.state_idx = list(range(0, steps + 1, every))
        if self.state_idx[-1] != steps:
            self.state_idx.append(steps)  # the final state is always kept
        self.step_idx = list(range(0, steps, every))
        self._spos = {k: i for i, k in enumerate(self.state_idx)}
        self._upos = {k: i for i, k in enumerate(self.step_idx)}
        self.buf = {}
        for name, shape in state_fields.items():
            self.buf[name] = torch.full((len(self.state_idx), batch) + tuple(shape), float("nan"),
                                        dtype=dtype, device=device)
        for name, shape in step_fields.items():
            self.buf[name] = torch.full((len(self.step_idx), batch) + tuple(shape), float("nan"),
                                        dtype=dtype, device=device)
        self.kind = {**{n: "state" for n in state_fields}, **{n: "step" for n in step_fields}}

    def state(self, k, **values):
        """Keep the state values of step k (a kept sample of the T+1 grid)."""
        i = self._spos.get(k)
        if i is not None:
            for n, v in values.items():
                self.buf[n][i] = v

    def step(self, k, values: dict):
        """Keep the per-step values of step k (a kept sample of the T grid)."""
        i = self._upos.get(k)
        if i is not None:
            for n, v in values.items():
                if n in self.buf:
                    self.buf[n][i] = v

    def numpy(self, diverged_step: np.ndarray) -> dict:
        """The recorded arrays on the host; a diverged ship's samples after its step are NaN."""
        out = {}
        s_idx, u_idx = np.array(self.state_idx), np.array(self.step_idx)
        for n, b in self.buf.items():
            a = b.detach().cpu().numpy()
            if a.dtype.kind == "f":
                idx = s_idx if self.kind[n] == "state" else u_idx
                # samples at or after a ship's divergence step are NaN
                after = idx[:, None] >= diverged_step[None, :]
                a[after] = np.nan
            out[n] = a
        out["step_index"] = s_idx
        out["input_step_index"] = u_idx
        return out
